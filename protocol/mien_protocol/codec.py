"""The sans-I/O codec: ``encode(msg) -> bytes`` and ``decode(bytes) -> msg`` for the binary
messages of SPEC.md, ``encode_room_frame`` (the server's once-per-tick fast path), and the
JSON control messages re-exported from ``control``. Every message has exactly one valid
encoding; ``decode`` rejects every other byte string with a ``RemoteProtocolError``."""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum
from itertools import pairwise

from .control import decode_control, encode_control
from .errors import LocalProtocolError, RemoteProtocolError
from .messages import (
    MAX_SLOTS,
    AvatarEntry,
    BinaryMessage,
    Join,
    Ping,
    Pong,
    RoomFrame,
    Snapshot,
    SnapshotRequest,
    StateUpdate,
)
from .sequence import SEQ_MODULUS
from .wire import (
    U16,
    U32,
    Reader,
    check_slot,
    check_u32,
    encode_fields,
    read_entries,
    read_fields,
    read_joins,
    write_entries,
    write_join,
    write_varint,
)

__all__ = [
    "PROTOCOL_VERSION",
    "Kind",
    "decode",
    "decode_control",
    "encode",
    "encode_control",
    "encode_room_frame",
    "room_frame_update_count",
]

PROTOCOL_VERSION = 1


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
) -> bytes:
    """One RoomFrame's bytes, built once per tick and written to every member as is."""
    _check_seq(epoch, seq)
    n = len(updates)
    if n > MAX_SLOTS:
        raise LocalProtocolError(f"{n} updates in one frame (at most {MAX_SLOTS})")
    first = Kind.ROOM_FRAME | (FRAME_PRESENCE if joins or leaves else 0)
    out = bytearray()
    if n < _COUNT_ESCAPE:
        out.append(first | n)
    else:
        out.append(first | _COUNT_ESCAPE)
        out.append(n - _COUNT_ESCAPE)
    write_varint(out, epoch)
    out += U16.pack(seq)
    if joins or leaves:
        left = sorted(leaves)
        out.append(len(left))
        prev = -1
        for s in left:
            check_slot(s)
            if s == prev:
                raise LocalProtocolError(f"slot {s} leaves twice in one frame")
            out.append(s)
            prev = s
        _write_joins(out, joins, "joins")
        rejoined = {j.slot for j in joins}
        for e in updates:
            if e.slot in left and e.slot not in rejoined:
                raise LocalProtocolError(f"update for slot {e.slot}, which leaves in this frame")
    write_entries(out, list(updates))
    return bytes(out)


def _write_joins(out: bytearray, joins: Sequence[Join], what: str) -> None:
    ordered = sorted(joins, key=lambda j: j.slot)
    out.append(len(ordered))
    for a, b in pairwise(ordered):
        if a.slot == b.slot:
            raise LocalProtocolError(f"slot {a.slot} appears twice in {what}")
    for j in ordered:
        write_join(out, j)


def encode(msg: BinaryMessage) -> bytes:
    """The wire bytes of a binary message (values quantised; see ``quant.quantise``)."""
    if isinstance(msg, RoomFrame):
        return encode_room_frame(msg.epoch, msg.seq, msg.updates, msg.joins, msg.leaves)
    if isinstance(msg, StateUpdate):
        check_slot(msg.slot)
        mask, payload = encode_fields(msg.fields)
        if mask == 0:
            raise LocalProtocolError("StateUpdate has no fields")
        return bytes((Kind.STATE_UPDATE, msg.slot, mask)) + payload
    if isinstance(msg, Snapshot):
        _check_seq(msg.epoch, msg.seq)
        out = bytearray((Kind.SNAPSHOT,))
        write_varint(out, msg.epoch)
        out += U16.pack(msg.seq)
        _write_joins(out, msg.members, "members")
        members = {j.slot for j in msg.members}
        for e in msg.entries:
            if e.slot not in members:
                raise LocalProtocolError(f"snapshot entry for slot {e.slot}, not a member")
        out.append(len(msg.entries))
        write_entries(out, list(msg.entries))
        return bytes(out)
    if isinstance(msg, SnapshotRequest):
        return bytes((Kind.SNAPSHOT_REQUEST,))
    if isinstance(msg, Ping | Pong):
        check_u32(msg.nonce, "nonce")
        kind = Kind.PING if isinstance(msg, Ping) else Kind.PONG
        return bytes((kind,)) + U32.pack(msg.nonce)
    raise LocalProtocolError(f"not a binary message: {type(msg).__name__}")


def decode(data: bytes) -> BinaryMessage:
    """The message in ``data`` (one whole websocket binary message)."""
    r = Reader(bytes(data))
    first = r.u8("message kind")
    msg: BinaryMessage
    if first & Kind.ROOM_FRAME:
        msg = _decode_room_frame(r, first)
    elif first == Kind.STATE_UPDATE:
        b = r.u8("slot")
        if b >= MAX_SLOTS:
            raise RemoteProtocolError(f"slot {b} beyond the limit of {MAX_SLOTS - 1}")
        msg = StateUpdate(b, read_fields(r, r.u8("field mask")))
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


def room_frame_update_count(data: bytes) -> int:
    """How many avatar updates a RoomFrame holds, read from its first bytes only (for load
    tests that count what they receive without decoding it)."""
    if not data or not data[0] & Kind.ROOM_FRAME:
        raise RemoteProtocolError("not a RoomFrame")
    n = data[0] & FRAME_COUNT
    if n == _COUNT_ESCAPE:
        if len(data) < 2:
            raise RemoteProtocolError("truncated message: expected update count")
        n += data[1]
    return n


def _decode_room_frame(r: Reader, first: int) -> RoomFrame:
    n = first & FRAME_COUNT
    if n == _COUNT_ESCAPE:
        n += r.u8("update count")
        if n > MAX_SLOTS:
            raise RemoteProtocolError(f"update count {n} beyond the limit of {MAX_SLOTS}")
    epoch = r.varint("epoch")
    seq = r.u16("seq")
    joins: tuple[Join, ...] = ()
    leaves: tuple[int, ...] = ()
    if first & FRAME_PRESENCE:
        count = r.count("leave count", MAX_SLOTS)
        prev = -1
        left = []
        for _ in range(count):
            prev = r.slot("leave slot", prev)
            left.append(prev)
        leaves = tuple(left)
        joins = read_joins(r, "join")
        if not joins and not leaves:
            raise RemoteProtocolError("empty presence section: clear the presence flag")
    updates = read_entries(r, n)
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
