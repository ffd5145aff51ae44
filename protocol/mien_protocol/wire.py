"""The binary building blocks shared by every message (SPEC.md, "Building blocks"): a
bounds-checked ``Reader``, LEB128 varints, slots, avatar ids, and the field mask with its
payload. Encoders here trust their caller to have validated ranges; readers trust nothing
and raise ``RemoteProtocolError`` naming the problem ("truncated ..." when bytes run out).

Version 1 writes slots and counts as u8 (slots 0..127); version 2 writes them as varints
and extends an entry's slot byte (SPEC.md 2, 4.2), which leaves every v1 message with
slots below 127 and counts below 128 byte for byte the same."""

from __future__ import annotations

import struct
from itertools import pairwise
from typing import Any

from .errors import LocalProtocolError, RemoteProtocolError
from .fields import CODEC, FIELDS_VERSION, MASK_ESCAPE, MASK_ESCAPE_VERSION, spec
from .fields import DELTA as DELTA  # re-exported: the mask bits live in the field table
from .fields import EXPR_COUNTED as EXPR_COUNTED
from .fields import EXPR_FORM as EXPR_FORM
from .messages import (
    LATEST_VERSION,
    MAX_AVATAR_ID_LENGTH,
    AvatarEntry,
    Delta,
    Fields,
    Join,
    max_slots,
)
from .quant import WEIGHT_SCALE, expression_codes, field_values

# Field-mask bits, from the field table (bits 0-1 are the expression form: 0 absent,
# 1 or 2 pairs, 3 counted; EXPR_FORM, EXPR_COUNTED and DELTA come from mien_protocol.fields).
EYES = spec("eyes").bit
GAZE = spec("gaze").bit
GAZE_SPEED = spec("gaze_speed").bit
HEAD = spec("head").bit
WRINKLE = spec("wrinkle").bit
RESERVED = DELTA  # v1, v2: must be 0

#: In an entry's slot byte: this entry reuses the previous entry's mask (no mask byte).
REPEAT_MASK = 0x80
#: v2, in an entry's slot byte: slot 127 or above; a varint (slot - 127) follows.
SLOT_ESCAPE = 0x7F

MAXU32 = 0xFFFFFFFF
U16 = struct.Struct("<H")
U32 = struct.Struct("<I")


# Per version, the mask bits it does not have (a Reader is made per message).
_RESERVED = {v: ~CODEC.bits(v) for v in range(1, LATEST_VERSION + 1)}


class Reader:
    """A cursor over one message; every read names what it expected, for error text."""

    __slots__ = ("data", "max_slots", "pos", "reserved", "version", "wide")

    def __init__(self, data: bytes, version: int = 2) -> None:
        self.data = data
        self.pos = 0
        self.version = version
        self.wide = version >= 2  # v2: varint slots and counts
        self.max_slots = max_slots(version)
        reserved = _RESERVED.get(version)  # mask bits this version does not have
        self.reserved = ~CODEC.bits(version) if reserved is None else reserved

    def u8(self, what: str) -> int:
        pos = self.pos
        if pos >= len(self.data):
            raise RemoteProtocolError(f"truncated message: expected {what}")
        self.pos = pos + 1
        return self.data[pos]

    def take(self, n: int, what: str) -> bytes:
        end = self.pos + n
        if end > len(self.data):
            raise RemoteProtocolError(f"truncated message: expected {what}")
        chunk = self.data[self.pos : end]
        self.pos = end
        return chunk

    def u16(self, what: str) -> int:
        value: int = U16.unpack(self.take(2, what))[0]
        return value

    def u32(self, what: str) -> int:
        value: int = U32.unpack(self.take(4, what))[0]
        return value

    def varint(self, what: str) -> int:
        """An unsigned LEB128 varint of at most 32 bits, in its shortest form."""
        value = shift = 0
        for i in range(5):
            b = self.u8(what)
            value |= (b & 0x7F) << shift
            if not b & 0x80:
                if b == 0 and i > 0:
                    raise RemoteProtocolError(f"non-canonical varint for {what}")
                if value > MAXU32:
                    break
                return value
            shift += 7
        raise RemoteProtocolError(f"varint for {what} exceeds 32 bits")

    def count(self, what: str, limit: int) -> int:
        """A count: u8 in v1, varint in v2; at most ``limit``."""
        n = self.varint(what) if self.wide else self.u8(what)
        if n > limit:
            raise RemoteProtocolError(f"{what} {n} beyond the limit of {limit}")
        return n

    def slot(self, what: str, after: int = -1) -> int:
        """A slot (u8 in v1, varint in v2), below the version's slot limit and above
        ``after`` (lists ascend)."""
        s = self.varint(what) if self.wide else self.u8(what)
        if s >= self.max_slots:
            raise RemoteProtocolError(f"{what} {s} beyond the limit of {self.max_slots - 1}")
        if s <= after:
            raise RemoteProtocolError(f"{what}s not ascending: slot {s} after slot {after}")
        return s

    def entry_slot(self) -> tuple[int, bool]:
        """An entry's slot and repeat flag (SPEC.md 4.2)."""
        b = self.u8("entry slot")
        s = b & ~REPEAT_MASK
        if s == SLOT_ESCAPE and self.wide:
            s += self.varint("entry slot")
            if s >= self.max_slots:
                raise RemoteProtocolError(
                    f"entry slot {s} beyond the limit of {self.max_slots - 1}"
                )
        return s, bool(b & REPEAT_MASK)

    def mask(self) -> int:
        """An entry's field mask (SPEC.md 4.1): a byte; from v4 the byte MASK_ESCAPE (0,
        never a mask) announces a varint mask with a bit above 7."""
        b = self.u8("field mask")
        if b != MASK_ESCAPE or self.version < MASK_ESCAPE_VERSION:
            return b
        mask = self.varint("field mask")
        if mask <= 0xFF:
            raise RemoteProtocolError(
                f"non-canonical field mask 0x{mask:02x} after the escape: it fits the mask byte"
            )
        return mask

    def end(self) -> None:
        extra = len(self.data) - self.pos
        if extra:
            raise RemoteProtocolError(f"{extra} trailing byte(s) after the message")


def write_mask(out: bytearray, mask: int) -> None:
    """An entry's field mask (SPEC.md 4.1): one byte, or (v4, a bit above 7) MASK_ESCAPE
    and a varint. Callers have refused fields newer than the message's version."""
    if mask <= 0xFF:
        out.append(mask)
    else:
        out.append(MASK_ESCAPE)
        write_varint(out, mask)


def write_varint(out: bytearray, value: int) -> None:
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)


def check_u32(value: int, what: str) -> None:
    if type(value) is not int or not 0 <= value <= MAXU32:
        raise LocalProtocolError(f"{what} {value!r} is not in 0..{MAXU32}")


def check_slot(slot: int, version: int = 2) -> None:
    limit = max_slots(version)
    if type(slot) is not int or not 0 <= slot < limit:
        raise LocalProtocolError(f"slot {slot!r} is not in 0..{limit - 1}")


def write_count(out: bytearray, n: int, version: int) -> None:
    """A count or slot number: u8 in v1 (callers keep it below 256), varint in v2."""
    if version >= 2:
        write_varint(out, n)
    else:
        out.append(n)


def write_entry_slot(out: bytearray, slot: int, repeat: bool, version: int) -> None:
    flag = REPEAT_MASK if repeat else 0
    if slot < SLOT_ESCAPE or version < 2:
        out.append(slot | flag)
    else:
        out.append(SLOT_ESCAPE | flag)
        write_varint(out, slot - SLOT_ESCAPE)


def _valid_avatar_id(raw: bytes) -> bool:
    return 1 <= len(raw) <= MAX_AVATAR_ID_LENGTH and all(0x21 <= b <= 0x7E for b in raw)


def write_join(out: bytearray, join: Join, version: int = 2) -> None:
    check_slot(join.slot, version)
    try:
        raw = join.avatar_id.encode("ascii")
    except (UnicodeEncodeError, AttributeError):
        raw = b""
    if not _valid_avatar_id(raw):
        raise LocalProtocolError(
            f"avatar id {join.avatar_id!r} is not 1..{MAX_AVATAR_ID_LENGTH} printable ASCII"
        )
    write_count(out, join.slot, version)
    out.append(len(raw))
    out += raw


def read_joins(r: Reader, what: str) -> tuple[Join, ...]:
    n = r.count(f"{what} count", r.max_slots)
    joins = []
    prev = -1
    for _ in range(n):
        prev = r.slot(f"{what} slot", prev)
        length = r.u8("avatar id length")
        raw = r.take(length, "avatar id")
        if not _valid_avatar_id(raw):
            raise RemoteProtocolError(
                f"avatar id of {length} bytes is not 1..{MAX_AVATAR_ID_LENGTH} printable ASCII"
            )
        joins.append(Join(prev, raw.decode("ascii")))
    return tuple(joins)


def encode_fields(f: Fields, version: int = LATEST_VERSION) -> tuple[int, bytes]:
    """The field mask and payload of ``f`` (values are quantised here) as protocol
    ``version`` carries it: a field newer than the version is not on its wire (a v3
    receiver never sees the mouth), so it is left out; the mask may come out 0."""
    values = field_values(f)
    if version < FIELDS_VERSION:
        values = _known(values, version)
    return CODEC.encode(values, expression_codes)


def _known(values: tuple[Any, ...], version: int) -> tuple[Any, ...]:
    """``values`` without the fields protocol ``version`` lacks."""
    return tuple(
        None if s.version > version else v for s, v in zip(CODEC.table, values, strict=True)
    )


def read_fields(r: Reader, mask: int) -> Fields:
    if mask & r.reserved:
        raise RemoteProtocolError(f"reserved field-mask bit set in mask 0x{mask:02x}")
    if mask == 0:
        raise RemoteProtocolError("empty field mask: an entry must carry a field")
    form = mask & EXPR_FORM
    expressions: tuple[tuple[int, float], ...] | None = None
    if form:
        n = form
        if form == EXPR_COUNTED:
            n = r.u8("expression count")
            if n in (1, 2):
                raise RemoteProtocolError(
                    f"non-canonical expression count {n}: use the short form in the mask"
                )
        pairs = []
        prev = -1
        for _ in range(n):
            eid = r.u8("expression id")
            q = r.u8("expression weight")
            if eid == prev:
                raise RemoteProtocolError(f"duplicate expression id {eid}")
            if eid < prev:
                raise RemoteProtocolError(f"expression ids out of order: {eid} after {prev}")
            if q == 0:
                raise RemoteProtocolError(f"zero weight for expression id {eid}: omit the id")
            pairs.append((eid, q / WEIGHT_SCALE))
            prev = eid
        expressions = tuple(pairs)
    vals = CODEC.read(r, mask)
    vals[0] = expressions
    return Fields(*vals)


def encode_delta(d: Delta, version: int = LATEST_VERSION) -> tuple[int, bytes]:
    """The field mask (with DELTA) and nibble payload of ``d`` (SPEC.md 4.4), without the
    fields protocol ``version`` lacks."""
    mask = DELTA
    nib: list[int] = []
    if d.expressions is not None:
        n = len(d.expressions)
        if n not in (1, 2):
            raise LocalProtocolError(f"a delta carries 1 or 2 expression steps, not {n}")
        mask |= n
        nib += (_nibble(x, "expression step") for x in d.expressions)
    bits, rest = CODEC.encode_delta_nibbles(_known(field_values(d), version))
    mask |= bits
    nib += rest
    if mask == DELTA:
        raise LocalProtocolError("a delta entry must carry a field")
    if len(nib) % 2:
        nib.append(0)
    return mask, bytes(nib[i] | nib[i + 1] << 4 for i in range(0, len(nib), 2))


def _nibble(x: int, what: str) -> int:
    if type(x) is not int or not -8 <= x <= 7:
        raise LocalProtocolError(f"delta {what} {x!r} is not in -8..7")
    return x & 0x0F


def delta_nibbles(mask: int) -> int:
    """How many nibbles a delta entry with ``mask`` carries."""
    return CODEC.delta_nibbles(mask)


def read_delta(r: Reader, mask: int) -> Delta:
    if mask & EXPR_FORM == EXPR_COUNTED:
        raise RemoteProtocolError(
            f"delta entry with counted expressions (mask 0x{mask:02x}): deltas take 1 or 2"
        )
    if mask == DELTA:
        raise RemoteProtocolError("empty field mask: an entry must carry a field")
    if mask & ~DELTA & r.reserved:
        raise RemoteProtocolError(f"reserved field-mask bit set in mask 0x{mask:02x}")
    n = delta_nibbles(mask)
    raw = r.take((n + 1) // 2, "delta payload")
    nib = []
    for b in raw:
        nib.append(b & 0x0F)
        nib.append(b >> 4)
    if n % 2 and nib.pop():
        raise RemoteProtocolError("non-canonical delta: the pad nibble is not 0")
    it = iter(nib)  # in mask-bit order
    form = mask & EXPR_FORM
    expressions = tuple((x - 16 if x > 7 else x) for x in (next(it) for _ in range(form)))
    vals = CODEC.read_delta_nibbles(it, mask)
    vals[0] = expressions if form else None
    return Delta(*vals)


def write_entries(
    out: bytearray, entries: tuple[AvatarEntry, ...] | list[AvatarEntry], version: int = 2
) -> None:
    """Entries by ascending slot; an entry whose mask equals the previous one's sets
    REPEAT_MASK in its slot byte instead of repeating the mask."""
    prev_slot = -1
    prev_mask = -1
    for e in sorted(entries, key=_entry_slot) if _unsorted(entries) else entries:
        check_slot(e.slot, version)
        if e.slot == prev_slot:
            raise LocalProtocolError(f"slot {e.slot} has two entries in one message")
        if isinstance(e.fields, Delta):
            if version < 3:
                raise LocalProtocolError(f"a delta entry (slot {e.slot}) needs protocol v3")
            mask, payload = encode_delta(e.fields, version)
        else:
            mask, payload = encode_fields(e.fields, version)
        if mask == 0:
            raise LocalProtocolError(
                f"entry for slot {e.slot} has no fields (in protocol v{version})"
            )
        write_entry_slot(out, e.slot, mask == prev_mask, version)
        if mask != prev_mask:
            if mask <= 0xFF:
                out.append(mask)
            else:
                write_mask(out, mask)
        out += payload
        prev_slot, prev_mask = e.slot, mask


def _entry_slot(e: AvatarEntry) -> int:
    return e.slot


def _unsorted(entries: tuple[AvatarEntry, ...] | list[AvatarEntry]) -> bool:
    return any(a.slot > b.slot for a, b in pairwise(entries))


def read_entries(r: Reader, n: int, deltas: bool = False) -> tuple[AvatarEntry, ...]:
    """``n`` entries; ``deltas``: delta entries are allowed (a v3 RoomFrame)."""
    entries = []
    prev_slot = -1
    prev_mask = -1
    for _ in range(n):
        slot, repeat = r.entry_slot()
        if slot <= prev_slot:
            raise RemoteProtocolError(f"entry slots not ascending: slot {slot} after {prev_slot}")
        if repeat:
            if prev_mask < 0:
                raise RemoteProtocolError("repeat-mask flag on the first entry")
            mask = prev_mask
        else:
            mask = r.u8("field mask")
            if not mask and r.version >= MASK_ESCAPE_VERSION:
                r.pos -= 1
                mask = r.mask()
            if mask == prev_mask:
                raise RemoteProtocolError(
                    f"non-canonical entry: mask 0x{mask:02x} repeats the previous entry's"
                    " (set the repeat flag instead)"
                )
        if mask & DELTA and deltas:
            entries.append(AvatarEntry(slot, read_delta(r, mask)))
        else:
            if mask & DELTA and r.version >= 3:  # before v3 it is the reserved bit
                raise RemoteProtocolError(f"delta entry outside a v3 RoomFrame (mask 0x{mask:02x})")
            entries.append(AvatarEntry(slot, read_fields(r, mask)))
        prev_slot, prev_mask = slot, mask
    return tuple(entries)
