"""Field blocks: an avatar's field mask and payload kept as their wire bytes (``mask u8,
payload``, SPEC.md 4.1), for a relay that merges and forwards state without turning it
into floats and back. A server takes the block straight out of a StateUpdate
(``parse_state_update``, which accepts exactly what ``decode`` accepts), merges blocks per
field (``merge``, latest wins) and writes them into a RoomFrame or Snapshot
(``encode_room_frame_blocks``, ``encode_snapshot_blocks``) with the same bytes ``encode``
would produce for the decoded messages.

A block's parts are byte strings or None, one per row of the field table
(``mien_protocol.fields``) in mask-bit order: expressions (its form is implied by the
length: 2 bytes = one pair, 4 = two pairs, otherwise the counted form), eyes, gaze, gaze
speed, head, wrinkle. A v3 server also keeps each avatar's full state as
parts and writes a block as a delta against them (``delta_block``, SPEC.md 4.4)."""

from __future__ import annotations

from collections.abc import Sequence

from .codec import PROTOCOL_VERSION, Kind, decode, write_frame_head, write_joins, write_presence
from .errors import LocalProtocolError, RemoteProtocolError
from .fields import CODEC, DELTA, EXPR_COUNTED, EXPR_FORM, FIELDS_VERSION, MASK_ESCAPE
from .messages import DEFAULT_FIELDS, LATEST_VERSION, Fields, Join, StateUpdate, max_slots
from .sequence import SEQ_MODULUS
from .wire import (
    U16,
    Reader,
    check_u32,
    encode_fields,
    read_fields,
    write_count,
    write_entry_slot,
    write_mask,
    write_varint,
)

Parts = list[bytes | None]

# Derived from the field table at import (the hot paths below index these, they never
# walk the table): the non-expression fields a block can carry, in payload order.
_ROWS = CODEC.fields
_BITS = tuple(f.spec.bit for f in _ROWS)
_SIZES = tuple(f.spec.nbytes for f in _ROWS)
_FIELD_BITS = sum(_BITS)
_BYTE_BITS = sum(b for b in _BITS if b < DELTA)  # the fields a one-byte mask can carry
#: Parts per block: expressions, then one per field of _ROWS.
NPARTS = 1 + len(_ROWS)


def _fast_plan(mask: int) -> tuple[int, tuple[int, ...]] | None:
    """(payload size after the expressions, offsets of i8 bytes that must not be 0x80) of
    a mask whose bytes ``parse_state_update`` can check itself; None: let ``decode`` do
    it (counted expressions, an invalid mask, a field whose codes leave gaps elsewhere)."""
    if mask & EXPR_FORM == EXPR_COUNTED or not mask or mask & ~(EXPR_FORM | _BYTE_BITS):
        return None
    size = 2 * (mask & EXPR_FORM)
    i8: list[int] = []
    pos = 0
    for f in _ROWS:
        s = f.spec
        if mask & s.bit:
            if s.code == "i8" and (s.lo, s.hi) == (-127, 127):
                i8 += range(pos, pos + s.nbytes)
            elif (s.lo, s.hi) != ((0, 15) if s.code == "u4" else (0, 255)):
                return None
            pos += s.nbytes
    return size + pos, tuple(i8)


_FAST = [_fast_plan(m) for m in range(256)]
# The fixed payload size of each mask; -1 where it is not fixed or the mask is invalid.
_FIXED_SIZE = [-1 if p is None else p[0] for p in _FAST]
_I8_AT = [() if p is None else p[1] for p in _FAST]


def mask_of(block: bytes) -> tuple[int, int]:
    """(mask, where the payload starts) of a block: its first byte, or after MASK_ESCAPE
    the varint (a v4 mask with a bit above 7, SPEC.md 4.1)."""
    b = block[0]
    if b != MASK_ESCAPE:
        return b, 1
    mask = shift = 0
    pos = 1
    while True:
        c = block[pos]
        mask |= (c & 0x7F) << shift
        pos += 1
        if not c & 0x80:
            return mask, pos
        shift += 7


def _mask_bytes(mask: int) -> bytes:
    if mask <= 0xFF:
        return bytes((mask,))
    out = bytearray()
    write_mask(out, mask)
    return bytes(out)


def presence(mask: int) -> int:
    """The fields a mask carries, one bit each (bit 0: expressions, bits 2-6 as in the
    mask): ``presence(a) & ~presence(b) == 0`` means b carries every field a does."""
    return (1 if mask & EXPR_FORM else 0) | (mask & _FIELD_BITS)


def block_of(fields: Fields) -> bytes:
    """The block of ``fields`` (quantised; LocalProtocolError when there is none)."""
    mask, payload = encode_fields(fields)
    if mask == 0:
        raise LocalProtocolError("an entry must carry a field")
    return _mask_bytes(mask) + payload


def fields_of(block: bytes) -> Fields:
    """The fields a valid block holds."""
    mask, pos = mask_of(block)
    return read_fields(Reader(block[pos:], LATEST_VERSION), mask)


def for_version(block: bytes, version: int) -> bytes | None:
    """``block`` as a member of protocol ``version`` may see it: without the fields that
    version lacks (None when nothing is left). Blocks of v1-v3 fields come back as is."""
    if block[0] != MASK_ESCAPE:
        return block
    mask, _ = mask_of(block)
    if not mask & ~CODEC.bits(version) & ~DELTA:
        return block
    p = parts(block)
    for i, f in enumerate(_ROWS):
        if f.spec.version > version:
            p[i + 1] = None
    if all(x is None for x in p):
        return None
    return join(p)


#: The block of DEFAULT_FIELDS: what a Snapshot need not carry.
DEFAULT_BLOCK = block_of(DEFAULT_FIELDS)


def parse_state_update(data: bytes, version: int = PROTOCOL_VERSION) -> tuple[int, bytes]:
    """(slot, block) of the StateUpdate in ``data``. Accepts exactly what ``decode``
    accepts (the common shapes are checked on the bytes; anything else is decoded, which
    raises the precise RemoteProtocolError)."""
    n = len(data)
    if n >= 4 and data[0] == Kind.STATE_UPDATE:
        slot = data[1]
        m = 2  # where the mask is
        if slot >= 0x80:  # a two-byte varint slot (v2), canonical: second byte nonzero
            b = data[2]
            slot = (slot & 0x7F) | b << 7 if version >= 2 and 0 < b < 0x80 else -1
            m = 3
        mask = data[m] if 0 <= slot < max_slots(version) else 0
        if _FIXED_SIZE[mask] == n - m - 1:
            pos = m + 1
            form = mask & EXPR_FORM
            ok = True
            if form == 1:
                ok = data[pos + 1] != 0
            elif form == 2:
                ok = data[pos + 1] != 0 and data[pos + 3] != 0 and data[pos] < data[pos + 2]
            pos += 2 * form
            for k in _I8_AT[mask]:
                if data[pos + k] == 0x80:  # i8 -128, outside -127..127
                    ok = False
            if ok:
                return slot, bytes(data[m:])
    msg = decode(data, version)
    if not isinstance(msg, StateUpdate):
        raise RemoteProtocolError(f"expected a StateUpdate, got {type(msg).__name__}")
    return msg.slot, block_of(msg.fields)


def _part_plan(mask: int) -> tuple[tuple[int, int], ...]:
    """(part index, size) of each non-expression field ``mask`` carries, in order."""
    return tuple((i + 1, _SIZES[i]) for i in range(NPARTS - 1) if mask & _BITS[i])


_PART_PLAN = [_part_plan(m) for m in range(256)]


def parts(block: bytes) -> Parts:
    """The parts of a valid block (see the module docstring)."""
    mask = block[0]
    if mask == MASK_ESCAPE:
        mask, pos = mask_of(block)
        plan = _part_plan(mask)
    else:
        pos = 1
        plan = _PART_PLAN[mask]
    out: Parts = [None] * NPARTS
    form = mask & EXPR_FORM
    if form:
        size = 2 * block[pos] + 1 if form == EXPR_COUNTED else 2 * form
        out[0] = block[pos : pos + size]
        pos += size
    for i, size in plan:
        end = pos + size
        out[i] = block[pos:end]
        pos = end
    return out


def join(p: Parts) -> bytes:
    """The block holding parts ``p`` (the inverse of ``parts``)."""
    mask = 0
    chunks: list[bytes] = [b""]
    expr = p[0]
    if expr is not None:
        n = len(expr)
        mask = 1 if n == 2 else 2 if n == 4 else EXPR_COUNTED
        chunks.append(expr)
    for i in range(NPARTS - 1):
        part = p[i + 1]
        if part is not None:
            mask |= _BITS[i]
            chunks.append(part)
    if not mask:
        raise LocalProtocolError("a block must carry a field")
    chunks[0] = _mask_bytes(mask)
    return b"".join(chunks)


# Per part: the protocol version that added its field (the expressions: 1).
_SINCE = (1, *(f.spec.version for f in _ROWS))


def join_for(p: Parts, version: int) -> bytes | None:
    """The block of full state ``p`` as protocol ``version`` carries it (without the
    fields it lacks; None when nothing is left): ``for_version(join(p), version)``
    without joining and parsing twice."""
    if version < FIELDS_VERSION:
        p = [x if since <= version else None for x, since in zip(p, _SINCE, strict=True)]
        if all(x is None for x in p):
            return None
    return join(p)


def merge(older: bytes, newer: bytes) -> bytes:
    """``older`` overlaid with ``newer``: per field, the latest present value wins."""
    a, b = older[0], newer[0]
    if a == MASK_ESCAPE or b == MASK_ESCAPE:
        a, b = mask_of(older)[0], mask_of(newer)[0]
    if not presence(a) & ~presence(b):
        return newer  # newer carries every field older has (continuous motion)
    p = parts(older)
    for i, part in enumerate(parts(newer)):
        if part is not None:
            p[i] = part
    return join(p)


#: The parts of DEFAULT_BLOCK: the state of a slot that never sent anything.
DEFAULT_PARTS: Parts = parts(DEFAULT_BLOCK)


def overlay(state: Parts, block: bytes) -> None:
    """Write the fields ``block`` carries into the full state ``state`` (in place)."""
    for i, part in enumerate(parts(block)):
        if part is not None:
            state[i] = part


def delta_block(state: Parts, block: bytes) -> bytes | None:
    """``block`` as a delta block (SPEC.md 4.4: mask with DELTA, nibble payload) against
    the full state ``state`` the receivers hold, or None when a field does not fit (a step
    beyond -8..7; expressions counted, or with other ids than the state's). A block with
    v4 fields gives a v4 delta (give v3 receivers ``for_version(block, 3)``)."""
    mask, pos = block[0], 1
    if mask == MASK_ESCAPE:
        mask, pos = mask_of(block)
    form = mask & EXPR_FORM
    nib: list[int] = []
    if form:
        old = state[0]
        size = 2 * form
        if form == EXPR_COUNTED or old is None or len(old) != size:
            return None
        for k in range(0, size, 2):
            if block[pos + k] != old[k]:
                return None
            d = block[pos + k + 1] - old[k + 1]
            if not -8 <= d <= 7:
                return None
            nib.append(d & 0x0F)
        pos += size
    for bit, i, n, signed, absolute in _DELTA_PLAN[mask] if mask < 256 else _DELTA_FIELDS:
        if mask & bit:
            if absolute:  # 4-bit codes go as themselves, two nibbles a byte
                # (as many as the field has codes: the mouth's one byte holds one)
                codes = [
                    (block[pos + k // 2] >> (4 * (k % 2))) & 0x0F for k in range(_ABS_NIBBLES[bit])
                ]
                nib.extend(codes)
                pos += n
                continue
            old = state[i]
            assert old is not None
            for k in range(n):
                # i8 codes: x ^ 0x80 maps -128..127 onto 0..255 in order
                d = (block[pos + k] ^ 0x80) - (old[k] ^ 0x80) if signed else block[pos + k] - old[k]
                if not -8 <= d <= 7:
                    return None
                nib.append(d & 0x0F)
            pos += n
    if len(nib) % 2:
        nib.append(0)
    head = bytes((mask | DELTA,)) if mask < DELTA else _mask_bytes(mask | DELTA)
    return head + bytes(nib[k] | nib[k + 1] << 4 for k in range(0, len(nib), 2))


# (mask bit, part index, bytes, signed, absolute) of the fields after the expressions,
# and per one-byte mask just those it carries
_DELTA_FIELDS = tuple(
    (f.spec.bit, i + 1, f.spec.nbytes, f.spec.code == "i8", f.abs_delta)
    for i, f in enumerate(_ROWS)
)
_DELTA_PLAN = [tuple(x for x in _DELTA_FIELDS if m & x[0]) for m in range(256)]
# nibbles (codes) of each absolute field, by mask bit
_ABS_NIBBLES = {f.spec.bit: f.spec.nibbles for f in _ROWS if f.abs_delta}


def _check_seq(epoch: int, seq: int) -> None:
    check_u32(epoch, "epoch")
    if not 0 <= seq < SEQ_MODULUS:
        raise LocalProtocolError(f"seq {seq!r} is not in 0..{SEQ_MODULUS - 1}")


def _visible(entries: Sequence[tuple[int, bytes]], version: int) -> Sequence[tuple[int, bytes]]:
    """``entries`` as members of ``version`` see them (``for_version``; entries left
    empty dropped). Only a block with an escaped mask can change, so most frames pass."""
    if version >= FIELDS_VERSION or all(b[0] != MASK_ESCAPE for _, b in entries):
        return entries
    out = []
    for s, b in entries:
        v = for_version(b, version)
        if v is not None:
            out.append((s, v))
    return out


def _write_blocks(out: bytearray, entries: Sequence[tuple[int, bytes]], version: int) -> None:
    prev_slot = -1
    prev_mask = -1
    for slot, block in entries:
        if slot <= prev_slot:
            raise LocalProtocolError(f"entry slots not ascending: {slot} after {prev_slot}")
        mask = block[0]
        start = 1
        if mask == MASK_ESCAPE:  # a v4 mask (the caller gave older members for_version)
            mask, start = mask_of(block)
        if mask == prev_mask:
            if slot < 0x7F:
                out.append(slot | 0x80)
            else:
                write_entry_slot(out, slot, True, version)
            out += block[start:]
        else:
            if slot < 0x7F:
                out.append(slot)
            else:
                write_entry_slot(out, slot, False, version)
            out += block
        prev_slot, prev_mask = slot, mask


def presence_section(
    joins: Sequence[Join], leaves: Sequence[int], version: int = PROTOCOL_VERSION
) -> bytes:
    """A RoomFrame's presence section (leaves ascending), for ``encode_room_frame_blocks``."""
    out = bytearray()
    write_presence(out, joins, sorted(leaves), version)
    return bytes(out)


def encode_room_frame_blocks(
    epoch: int,
    seq: int,
    entries: Sequence[tuple[int, bytes]],
    presence_bytes: bytes = b"",
    version: int = PROTOCOL_VERSION,
) -> bytes:
    """A RoomFrame from (slot, block) entries in ascending slot order and a presence
    section (``presence_section``; empty: none). The caller keeps updates off slots that
    leave in the same frame."""
    _check_seq(epoch, seq)
    entries = _visible(entries, version)
    out = bytearray()
    write_frame_head(out, epoch, seq, len(entries), bool(presence_bytes), version)
    out += presence_bytes
    _write_blocks(out, entries, version)
    return bytes(out)


def encode_snapshot_blocks(
    epoch: int,
    seq: int,
    members: Sequence[Join],
    entries: Sequence[tuple[int, bytes]],
    version: int = PROTOCOL_VERSION,
) -> bytes:
    """A Snapshot from members (ascending slots) and full-state blocks of members."""
    _check_seq(epoch, seq)
    entries = _visible(entries, version)
    out = bytearray((Kind.SNAPSHOT,))
    write_varint(out, epoch)
    out += U16.pack(seq)
    write_joins(out, members, "members", version)
    write_count(out, len(entries), version)
    _write_blocks(out, entries, version)
    return bytes(out)
