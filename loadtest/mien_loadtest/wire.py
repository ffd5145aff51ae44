"""What the load-test bots put on the wire and read back, per target: mien (protocol v3 StateUpdates
and RoomFrames, delta entries included), the naive FastAPI relay (one JSON text message per update),
the plain ``websockets`` broadcaster (a 13-byte binary state per update) and the batching peer (the
same 13-byte states in, the changed ones concatenated in slot order out, one message at most 90
times a second). Each target gets the same script events; ``Target.counts`` tells how many avatar
updates a received message holds (from its header only), ``Target.probe`` reads a probe avatar's
counter.

A probe's counter k travels in its gaze: x = (k mod 255) - 127, y = (k div 255 mod 255) - 127, in
gaze codes (65025 values, minutes at 30 Hz). In mien's v3 frames a probe's gaze mostly arrives as a
delta (the counter steps by one), so a receiver that notes probes holds each probe's gaze codes
(``held``), from its Snapshots, joins and every frame."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from dataclasses import dataclass

from mien_protocol.codec import encode
from mien_protocol.fields import CODEC, DELTA, EXPR_COUNTED, EXPR_FORM, MASK_ESCAPE, spec
from mien_protocol.messages import Fields, StateUpdate
from mien_protocol.quant import (
    angle_code,
    expression_codes,
    eyelid_code,
    gaze_code,
    speed_code,
    wrinkle_code,
)

COUNTER_RANGE = 255 * 255
TARGETS = ("mien", "batching", "naive", "websockets")


def counter_gaze(k: int) -> tuple[float, float]:
    """The gaze that carries counter ``k`` (exact after quantisation)."""
    k %= COUNTER_RANGE
    return ((k % 255 - 127) / 127, (k // 255 - 127) / 127)


def gaze_counter(x_code: int, y_code: int) -> int:
    return (x_code + 127) + 255 * (y_code + 127)


def client_frame(payload: bytes, text: bool = False) -> bytes:
    """A client websocket frame with mask key 0 (so the payload goes out as is)."""
    op = 0x81 if text else 0x82
    n = len(payload)
    if n < 126:
        head = bytes((op, 0x80 | n))
    elif n < 65536:
        head = bytes((op, 0x80 | 126)) + n.to_bytes(2, "big")
    else:
        head = bytes((op, 0x80 | 127)) + n.to_bytes(8, "big")
    return head + b"\0\0\0\0" + payload


# -- mien ----------------------------------------------------------------------------------

# Per mask, from the field table: the payload bytes after the expressions, and where the
# gaze sits after them (in bytes for an absolute entry, in nibbles for a delta). Masks up
# to the table's highest bit (v4's escaped masks included; SPEC.md 4.1).
_GAZE = spec("gaze").bit
_MASKS = range(2 * max(DELTA, *(f.spec.bit for f in CODEC.fields)))
_FIXED = [CODEC.fixed_size(m) for m in _MASKS]
_GAZE_AT = [CODEC.fixed_size(m & (_GAZE - 1)) for m in _MASKS]
_DELTA_BYTES = [(CODEC.delta_nibbles(m & ~DELTA) + 1) // 2 for m in _MASKS]
_GAZE_NIBBLE = [CODEC.delta_nibbles(m & (_GAZE - 1)) for m in _MASKS]


def _expr_size(data: bytes, pos: int, mask: int) -> int:
    form = mask & EXPR_FORM
    return 1 + 2 * data[pos] if form == EXPR_COUNTED else 2 * form


def _entry_size(data: bytes, pos: int, mask: int) -> int:
    """The payload size of a field mask at ``pos`` (counted expressions read their count)."""
    return _expr_size(data, pos, mask) + _FIXED[mask]


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = data[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, pos
        shift += 7


def mien_counts(payload: bytes, size: int | None = None) -> int:
    """Avatar updates in a binary message (0 unless it is a RoomFrame), from its header.
    (Every ``*_counts`` takes the message's first bytes and its whole ``size``.)"""
    first = payload[0]
    if not first & 0x80:
        return 0
    n = first & 0x3F
    if n == 63:
        n += _varint(payload, 1)[0]
    return n


def _nibble(data: bytes, start: int, i: int) -> int:
    v = data[start + i // 2] >> (4 * (i % 2)) & 0x0F
    return v - 16 if v > 7 else v


def _gaze_offset(data: bytes, pos: int, mask: int) -> int:
    return pos + _expr_size(data, pos, mask) + _GAZE_AT[mask]


def _joins(
    payload: bytes,
    pos: int,
    probes: int,
    held: dict[int, list[int]],
    members: set[int] | None,
) -> int:
    """Read a join list (count, then slot, id length, id each): a joined probe starts at
    gaze 0, 0. Returns the position after it."""
    count, pos = _varint(payload, pos)
    for _ in range(count):
        slot, pos = _varint(payload, pos)
        if slot < probes:
            held[slot] = [0, 0]
        if members is not None:
            members.add(slot)
        pos += 1 + payload[pos]
    return pos


def _entries(
    payload: bytes, pos: int, n: int, probes: int, held: dict[int, list[int]]
) -> list[tuple[int, int]]:
    """The probes' gaze in the first of ``n`` entries (probes hold the lowest slots),
    absolute or as deltas against ``held``: (slot, counter) for each, ``held`` updated."""
    out: list[tuple[int, int]] = []
    mask = 0
    for _ in range(n):
        b = payload[pos]
        slot = b & 0x7F
        if slot >= probes or slot == 0x7F:
            break
        pos += 1
        if not b & 0x80:
            mask = payload[pos]
            pos += 1
            if mask == MASK_ESCAPE:  # v4: the mask follows as a varint
                mask, pos = _varint(payload, pos)
        if mask & 0x80:  # a delta entry (SPEC.md 4.4): gaze nibbles follow expressions, eyes
            if mask & _GAZE:
                h = held.get(slot)
                if h is not None:
                    i = _GAZE_NIBBLE[mask]
                    h[0] += _nibble(payload, pos, i)
                    h[1] += _nibble(payload, pos, i + 1)
                    out.append((slot, gaze_counter(h[0], h[1])))
            pos += _DELTA_BYTES[mask]
            continue
        if mask & _GAZE:
            x, y = struct.unpack_from("<bb", payload, _gaze_offset(payload, pos, mask))
            held[slot] = [x, y]
            out.append((slot, gaze_counter(x, y)))
        pos += _entry_size(payload, pos, mask)
    return out


def mien_probe(
    payload: bytes,
    probes: int,
    held: dict[int, list[int]],
    members: set[int] | None = None,
) -> list[tuple[int, int]]:
    """(probe slot, counter) for each probe (slots below ``probes``) whose gaze a RoomFrame
    updates, absolute or as a delta against ``held`` (probe slot -> gaze codes, kept
    up to date here from Snapshots, joins, leaves and entries). ``members``, if given, is
    kept as the slots the room has announced."""
    first = payload[0]
    if first == 0x01:  # a Snapshot: what is held starts again from it (not an arrival)
        held.clear()
        if members is not None:
            members.clear()
        pos = _joins(payload, _varint(payload, 1)[1] + 2, probes, held, members)
        n, pos = _varint(payload, pos)
        _entries(payload, pos, n, probes, held)
        return []
    if not first & 0x80:
        return []
    n = first & 0x3F
    pos = 1
    if n == 63:
        extra, pos = _varint(payload, 1)
        n += extra
    pos = _varint(payload, pos)[1] + 2  # epoch, seq
    if first & 0x40:  # presence: leaves, then joins
        count, pos = _varint(payload, pos)
        for _ in range(count):
            slot, pos = _varint(payload, pos)
            held.pop(slot, None)
            if members is not None:
                members.discard(slot)
        pos = _joins(payload, pos, probes, held, members)
    return _entries(payload, pos, n, probes, held)


def mien_update(slot: int, fields: Fields) -> bytes:
    return client_frame(encode(StateUpdate(slot, fields)))


# -- the naive relay: JSON per message -----------------------------------------------------


def naive_update(slot: int, fields: Fields) -> bytes:
    """What a user writes: the changed fields as JSON, the slot first."""
    obj: dict[str, object] = {"slot": slot}
    if fields.expressions is not None:
        obj["expressions"] = [[i, round(w, 3)] for i, w in fields.expressions]
    if fields.eyes is not None:
        obj["eyes"] = [round(v, 3) for v in fields.eyes]
    if fields.gaze is not None:
        obj["gaze"] = [round(v, 4) for v in fields.gaze]
    if fields.gaze_speed is not None:
        obj["gaze_speed"] = fields.gaze_speed
    if fields.head is not None:
        obj["head"] = [round(v, 2) for v in fields.head]
    if fields.wrinkle is not None:
        obj["wrinkle"] = round(fields.wrinkle, 3)
    return client_frame(json.dumps(obj, separators=(",", ":")).encode(), text=True)


def naive_counts(payload: bytes, size: int | None = None) -> int:
    return 1


def naive_probe(
    payload: bytes, probes: int, held: dict[int, list[int]], members: set[int] | None = None
) -> list[tuple[int, int]]:
    # b'{"slot":N,' with N a digit below 10 (probes are the first few slots)
    if len(payload) > 10 and payload[9] == 0x2C and payload[8] - 48 < probes:
        obj = json.loads(payload)
        gaze = obj.get("gaze")
        if gaze is not None:
            return [(obj["slot"], gaze_counter(gaze_code(gaze[0]), gaze_code(gaze[1])))]
    return []


# -- the websockets broadcaster: 13 bytes of full state ------------------------------------

_WS13 = struct.Struct("<HBBBBbbBbbbB")  # slot, mask, expr id, weight, eyes, gaze x, y, speed,
# yaw, pitch, roll, wrinkle = 13 bytes


class Ws13State:
    """The full state a 13-byte message carries, updated by each script event."""

    __slots__ = ("v",)

    def __init__(self) -> None:
        self.v = [0, 0, 0, 0, 0, 48, 0, 0, 0, 0]

    def message(self, slot: int, f: Fields) -> bytes:
        v = self.v
        if f.expressions is not None:
            pairs = expression_codes(f.expressions)
            v[0], v[1] = pairs[0] if pairs else (0, 0)
        if f.eyes is not None:
            v[2] = eyelid_code(f.eyes[0]) | eyelid_code(f.eyes[1]) << 4
        if f.gaze is not None:
            v[3], v[4] = gaze_code(f.gaze[0]), gaze_code(f.gaze[1])
        if f.gaze_speed is not None:
            v[5] = speed_code(f.gaze_speed)
        if f.head is not None:
            v[6], v[7], v[8] = (angle_code(a) for a in f.head)
        if f.wrinkle is not None:
            v[9] = wrinkle_code(f.wrinkle)
        return client_frame(_WS13.pack(slot, 0x7F, *v))


def ws13_counts(payload: bytes, size: int | None = None) -> int:
    return 1


def ws13_probe(
    payload: bytes, probes: int, held: dict[int, list[int]], members: set[int] | None = None
) -> list[tuple[int, int]]:
    if len(payload) == 13 and payload[0] < probes and payload[1] == 0:
        x, y = struct.unpack_from("<bb", payload, 6)
        return [(payload[0], gaze_counter(x, y))]
    return []


def batch_counts(payload: bytes, size: int | None = None) -> int:
    """13-byte states, concatenated: the count is in the size, not the first bytes (the
    bots pass only those; counting them capped every batch at 4)."""
    return (len(payload) if size is None else size) // 13


def batch_probe(
    payload: bytes, probes: int, held: dict[int, list[int]], members: set[int] | None = None
) -> list[tuple[int, int]]:
    """The probes' counters in a batch: 13-byte states in slot order, so the probes (the
    lowest slots) come first and the scan stops at the first other slot."""
    out: list[tuple[int, int]] = []
    for pos in range(0, len(payload) - 12, 13):
        slot = payload[pos] | payload[pos + 1] << 8
        if slot >= probes:
            break
        x, y = struct.unpack_from("<bb", payload, pos + 6)
        out.append((slot, gaze_counter(x, y)))
    return out


@dataclass(frozen=True)
class Target:
    name: str
    counts: Callable[[bytes, int], int]  # (the message's first bytes, its size)
    probe: Callable[[bytes, int, dict[int, list[int]], set[int] | None], list[tuple[int, int]]]


TARGET = {
    "mien": Target("mien", mien_counts, mien_probe),
    "batching": Target("batching", batch_counts, batch_probe),
    "naive": Target("naive", naive_counts, naive_probe),
    "websockets": Target("websockets", ws13_counts, ws13_probe),
}
