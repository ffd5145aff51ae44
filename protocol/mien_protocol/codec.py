"""The sans-I/O codec: ``encode(msg) -> bytes`` and ``decode(bytes) -> msg`` for the binary
messages of SPEC.md, ``encode_room_frame`` (the server's once-per-tick fast path), and the
JSON control messages re-exported from ``control``. Every message has exactly one valid
encoding; ``decode`` rejects every other byte string with a ``RemoteProtocolError``.
``version`` (default: ``PROTOCOL_VERSION``) is the one the connection's Hello fixed: v2
widens slots and counts (SPEC.md 1, 2)."""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum
from itertools import pairwise

from .control import decode_control, encode_control
from .errors import LocalProtocolError, RemoteProtocolError
from .messages import (
    DELTA_VERSION,
    PROTOCOL_VERSION,
    AvatarEntry,
    BinaryMessage,
    Delta,
    Join,
    Ping,
    Pong,
    RoomFrame,
    Snapshot,
    SnapshotRequest,
    StateUpdate,
    max_slots,
)
from .sequence import SEQ_MODULUS
from .wire import (
    DELTA,
    U16,
    U32,
    Reader,
    check_slot,
    check_u32,
    encode_fields,
    read_entries,
    read_fields,
    read_joins,
    write_count,
    write_entries,
    write_join,
    write_mask,
    write_varint,
)

__all__ = [
    "PROTOCOL_VERSION",
    "SUPPORTED_VERSIONS",
    "Kind",
    "decode",
    "decode_control",
    "encode",
    "encode_control",
    "encode_room_frame",
    "room_frame_update_count",
]

#: Versions a server speaks; the Hello picks one for the connection (SPEC.md 1). v5's
#: binary messages are v4's (it changes the Roster's members only).
SUPPORTED_VERSIONS = (1, 2, 3, 4, 5)


class Kind(IntEnum):
    """The first byte of a binary message. Any first byte with the top bit set is a
    RoomFrame, whose low bits carry a presence flag and the update count."""

    SNAPSHOT = 0x01
    STATE_UPDATE = 0x02
    SNAPSHOT_REQUEST = 0x03
    PING = 0x04
    PONG = 0x05
    ROOM_FRAME = 0x80


FRAME_PRESENCE = 0x40  # RoomFrame first byte: a presence section follows the header
FRAME_COUNT = 0x3F  # RoomFrame first byte: update count, or 63 = a count byte follows
_COUNT_ESCAPE = 63


def _check_seq(epoch: int, seq: int) -> None:
    check_u32(epoch, "epoch")
    if type(seq) is not int or not 0 <= seq < SEQ_MODULUS:
        raise LocalProtocolError(f"seq {seq!r} is not in 0..{SEQ_MODULUS - 1}")


def encode_room_frame(
    epoch: int,
    seq: int,
    updates: Sequence[AvatarEntry],
    joins: Sequence[Join] = (),
    leaves: Sequence[int] = (),
    version: int = PROTOCOL_VERSION,
) -> bytes:
    """One RoomFrame's bytes, built once per tick and written to every member as is."""
    _check_seq(epoch, seq)
    n = len(updates)
    limit = max_slots(version)
    if n > limit:
        raise LocalProtocolError(f"{n} updates in one frame (at most {limit})")
    out = bytearray()
    write_frame_head(out, epoch, seq, n, bool(joins or leaves), version)
    if joins or leaves:
        left = sorted(leaves)
        write_presence(out, joins, left, version)
        rejoined = {j.slot for j in joins}
        for e in updates:
            if e.slot in left and e.slot not in rejoined:
                raise LocalProtocolError(f"update for slot {e.slot}, which leaves in this frame")
    write_entries(out, list(updates), version)
    return bytes(out)


def write_frame_head(
    out: bytearray, epoch: int, seq: int, n: int, presence: bool, version: int
) -> None:
    """A RoomFrame's first byte(s), epoch and seq, for ``n`` updates (SPEC.md 5.2)."""
    first = Kind.ROOM_FRAME | (FRAME_PRESENCE if presence else 0)
    if n < _COUNT_ESCAPE:
        out.append(first | n)
    else:
        out.append(first | _COUNT_ESCAPE)
        write_count(out, n - _COUNT_ESCAPE, version)
    write_varint(out, epoch)
    out += U16.pack(seq)


def write_presence(
    out: bytearray, joins: Sequence[Join], leaves: Sequence[int], version: int
) -> None:
    """A RoomFrame's presence section: ``leaves`` (ascending slots), then ``joins``."""
    write_count(out, len(leaves), version)
    prev = -1
    for s in leaves:
        check_slot(s, version)
        if s == prev:
            raise LocalProtocolError(f"slot {s} leaves twice in one frame")
        write_count(out, s, version)
        prev = s
    write_joins(out, joins, "joins", version)


def write_joins(out: bytearray, joins: Sequence[Join], what: str, version: int) -> None:
    ordered = sorted(joins, key=lambda j: j.slot)
    write_count(out, len(ordered), version)
    for a, b in pairwise(ordered):
        if a.slot == b.slot:
            raise LocalProtocolError(f"slot {a.slot} appears twice in {what}")
    for j in ordered:
        write_join(out, j, version)


def encode(msg: BinaryMessage, version: int = PROTOCOL_VERSION) -> bytes:
    """The wire bytes of a binary message (values quantised; see ``quant.quantise``)."""
    if isinstance(msg, RoomFrame):
        return encode_room_frame(msg.epoch, msg.seq, msg.updates, msg.joins, msg.leaves, version)
    if isinstance(msg, StateUpdate):
        check_slot(msg.slot, version)
        mask, payload = encode_fields(msg.fields, version)
        if mask == 0:
            raise LocalProtocolError(f"StateUpdate has no fields (in protocol v{version})")
        out = bytearray((Kind.STATE_UPDATE,))
        write_count(out, msg.slot, version)
        write_mask(out, mask)
        return bytes(out + payload)
    if isinstance(msg, Snapshot):
        _check_seq(msg.epoch, msg.seq)
        out = bytearray((Kind.SNAPSHOT,))
        write_varint(out, msg.epoch)
        out += U16.pack(msg.seq)
        write_joins(out, msg.members, "members", version)
        members = {j.slot for j in msg.members}
        for e in msg.entries:
            if isinstance(e.fields, Delta):
                raise LocalProtocolError(f"snapshot entry for slot {e.slot} is a Delta")
            if e.slot not in members:
                raise LocalProtocolError(f"snapshot entry for slot {e.slot}, not a member")
        write_count(out, len(msg.entries), version)
        write_entries(out, list(msg.entries), version)
        return bytes(out)
    if isinstance(msg, SnapshotRequest):
        return bytes((Kind.SNAPSHOT_REQUEST,))
    if isinstance(msg, Ping | Pong):
        check_u32(msg.nonce, "nonce")
        kind = Kind.PING if isinstance(msg, Ping) else Kind.PONG
        return bytes((kind,)) + U32.pack(msg.nonce)
    raise LocalProtocolError(f"not a binary message: {type(msg).__name__}")


def decode(data: bytes, version: int = PROTOCOL_VERSION) -> BinaryMessage:
    """The message in ``data`` (one whole websocket binary message)."""
    r = Reader(bytes(data), version)
    first = r.u8("message kind")
    msg: BinaryMessage
    if first & Kind.ROOM_FRAME:
        msg = _decode_room_frame(r, first)
    elif first == Kind.STATE_UPDATE:
        b = r.slot("slot")
        mask = r.u8("field mask")
        if not mask:  # the empty mask, or (v4) the escape before a wide one
            r.pos -= 1
            mask = r.mask()
        if mask & DELTA and r.version >= DELTA_VERSION:
            raise RemoteProtocolError(f"delta entry outside a v3 RoomFrame (mask 0x{mask:02x})")
        msg = StateUpdate(b, read_fields(r, mask))
    elif first == Kind.SNAPSHOT:
        msg = _decode_snapshot(r)
    elif first == Kind.SNAPSHOT_REQUEST:
        msg = SnapshotRequest()
    elif first == Kind.PING:
        msg = Ping(r.u32("ping nonce"))
    elif first == Kind.PONG:
        msg = Pong(r.u32("pong nonce"))
    else:
        raise RemoteProtocolError(f"unknown message kind 0x{first:02x}")
    r.end()
    return msg


def room_frame_update_count(data: bytes, version: int = PROTOCOL_VERSION) -> int:
    """How many avatar updates a RoomFrame holds, read from its first bytes only (for load
    tests that count what they receive without decoding it)."""
    if not data or not data[0] & Kind.ROOM_FRAME:
        raise RemoteProtocolError("not a RoomFrame")
    n = data[0] & FRAME_COUNT
    if n == _COUNT_ESCAPE:
        r = Reader(bytes(data[1:6]), version)
        n += r.count("update count", 1 << 32)
    return n


def _decode_room_frame(r: Reader, first: int) -> RoomFrame:
    n = first & FRAME_COUNT
    if n == _COUNT_ESCAPE:
        n += r.count("update count", 1 << 32)
        if n > r.max_slots:
            raise RemoteProtocolError(f"update count {n} beyond the limit of {r.max_slots}")
    epoch = r.varint("epoch")
    seq = r.u16("seq")
    joins: tuple[Join, ...] = ()
    leaves: tuple[int, ...] = ()
    if first & FRAME_PRESENCE:
        count = r.count("leave count", r.max_slots)
        prev = -1
        left = []
        for _ in range(count):
            prev = r.slot("leave slot", prev)
            left.append(prev)
        leaves = tuple(left)
        joins = read_joins(r, "join")
        if not joins and not leaves:
            raise RemoteProtocolError("empty presence section: clear the presence flag")
    updates = read_entries(r, n, r.version >= DELTA_VERSION)
    if leaves:
        gone = set(leaves).difference(j.slot for j in joins)
        for e in updates:
            if e.slot in gone:
                raise RemoteProtocolError(f"update for slot {e.slot}, which leaves in this frame")
    return RoomFrame(epoch, seq, updates, joins, leaves)


def _decode_snapshot(r: Reader) -> Snapshot:
    epoch = r.varint("epoch")
    seq = r.u16("seq")
    members = read_joins(r, "member")
    n = r.count("entry count", len(members))
    entries = read_entries(r, n)
    slots = {j.slot for j in members}
    for e in entries:
        if e.slot not in slots:
            raise RemoteProtocolError(f"snapshot entry for slot {e.slot}, not a member")
    return Snapshot(epoch, seq, entries, members)
