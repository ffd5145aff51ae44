"""Quantisation: the one place that turns field values into the small integers the wire
carries and back. Rounding is ``floor(x * scale + 0.5)`` (what JavaScript's ``Math.round``
does) followed by clamping to the field's range, so every implementation produces the
same bytes; ``quantise(msg)`` returns the message a receiver will decode from ``msg``."""

from __future__ import annotations

import math
from typing import TypeVar, cast

from .errors import LocalProtocolError, RemoteProtocolError
from .messages import (
    DEFAULT_FIELDS,
    MAX_EXPRESSION_ID,
    AvatarEntry,
    Delta,
    Fields,
    Message,
    RoomFrame,
    Snapshot,
    StateUpdate,
)

WEIGHT_SCALE = 255  # expression weight and wrinkle: u8, value = q / 255
EYELID_SCALE = 15  # eyelid closure: 4 bits, value = q / 15
GAZE_SCALE = 127  # gaze x, y: i8 in -127..127, value = q / 127
SPEED_SCALE = 4  # gaze speed: u8 in quarters per second, value = q / 4
ANGLE_MAX = 127  # head yaw, pitch, roll: i8 in whole degrees, -127..127
MAX_WEIGHTS = 255  # nonzero expression weights per message (the count is a u8)


def _code(x: float, scale: int, lo: int, hi: int, what: str) -> int:
    if not math.isfinite(x):
        raise LocalProtocolError(f"{what} is not a finite number: {x!r}")
    q = math.floor(x * scale + 0.5)
    return lo if q < lo else hi if q > hi else q


def weight_code(w: float) -> int:
    """An expression weight (0..1, clamped) as u8."""
    return _code(w, WEIGHT_SCALE, 0, 255, "expression weight")


def eyelid_code(e: float) -> int:
    """An eyelid closure (0 open .. 1 closed, clamped) as 0..15."""
    return _code(e, EYELID_SCALE, 0, 15, "eyelid")


def gaze_code(g: float) -> int:
    """A gaze coordinate (-1..1, clamped) as -127..127."""
    return _code(g, GAZE_SCALE, -127, 127, "gaze")


def speed_code(s: float) -> int:
    """A gaze speed (0..63.75 per second, clamped) in quarters per second."""
    return _code(s, SPEED_SCALE, 0, 255, "gaze speed")


def angle_code(a: float) -> int:
    """A head angle in degrees (-127..127, clamped) as whole degrees."""
    return _code(a, 1, -ANGLE_MAX, ANGLE_MAX, "head angle")


def wrinkle_code(w: float) -> int:
    """The wrinkle weight (0..1, clamped) as u8."""
    return _code(w, WEIGHT_SCALE, 0, 255, "wrinkle")


def expression_codes(weights: tuple[tuple[int, float], ...]) -> list[tuple[int, int]]:
    """The wire form of a weight vector: (id, u8) pairs, ascending ids, zero weights dropped
    (an id not listed weighs 0 anyway). Raises LocalProtocolError for bad or repeated ids."""
    seen: set[int] = set()
    out: list[tuple[int, int]] = []
    for eid, w in weights:
        if type(eid) is not int or not 0 <= eid <= MAX_EXPRESSION_ID:
            raise LocalProtocolError(f"expression id {eid!r} is not in 0..{MAX_EXPRESSION_ID}")
        if eid in seen:
            raise LocalProtocolError(f"expression id {eid} listed twice")
        seen.add(eid)
        q = weight_code(w)
        if q:
            out.append((eid, q))
    if len(out) > MAX_WEIGHTS:
        raise LocalProtocolError(f"{len(out)} nonzero expression weights (at most {MAX_WEIGHTS})")
    out.sort()
    return out


def quantise_fields(f: Fields) -> Fields:
    """``f`` as a receiver will see it: every value rounded to what the wire can carry."""
    return Fields(
        expressions=None
        if f.expressions is None
        else tuple((eid, q / WEIGHT_SCALE) for eid, q in expression_codes(f.expressions)),
        eyes=None
        if f.eyes is None
        else (eyelid_code(f.eyes[0]) / EYELID_SCALE, eyelid_code(f.eyes[1]) / EYELID_SCALE),
        gaze=None
        if f.gaze is None
        else (gaze_code(f.gaze[0]) / GAZE_SCALE, gaze_code(f.gaze[1]) / GAZE_SCALE),
        gaze_speed=None if f.gaze_speed is None else speed_code(f.gaze_speed) / SPEED_SCALE,
        head=None
        if f.head is None
        else (
            float(angle_code(f.head[0])),
            float(angle_code(f.head[1])),
            float(angle_code(f.head[2])),
        ),
        wrinkle=None if f.wrinkle is None else wrinkle_code(f.wrinkle) / WEIGHT_SCALE,
    )


class DeltaMismatch(RemoteProtocolError):
    """A delta entry that does not apply to the state this receiver holds (a code out of
    range, another number of expressions): it has lost sync and resyncs (SPEC.md 4.4)."""


DELTA_MIN, DELTA_MAX = -8, 7  # a signed nibble


def _step(base: int, d: int, lo: int, hi: int, what: str) -> int:
    q = base + d
    if not lo <= q <= hi:
        raise DeltaMismatch(f"{what} code {base} {d:+d} is out of {lo}..{hi}")
    return q


def apply_delta(base: Fields, d: Delta) -> Fields:
    """The fields ``d`` stands for, applied to ``base`` (a full state, as decoded): only
    the fields ``d`` carries, as an absolute entry would carry them. Raises DeltaMismatch
    when it does not apply."""
    full = DEFAULT_FIELDS.merge(base)
    expressions = eyes = gaze = head = None
    gaze_speed = wrinkle = None
    if d.expressions is not None:
        pairs = expression_codes(full.expressions or ())
        if len(pairs) != len(d.expressions):
            raise DeltaMismatch(
                f"delta for {len(d.expressions)} expression weight(s), the state has {len(pairs)}"
            )
        expressions = tuple(
            (eid, _step(q, dq, 1, 255, "expression weight") / WEIGHT_SCALE)
            for (eid, q), dq in zip(pairs, d.expressions, strict=True)
        )
    if d.eyes is not None:
        eyes = (d.eyes[0] / EYELID_SCALE, d.eyes[1] / EYELID_SCALE)
    if d.gaze is not None:
        g = full.gaze or (0.0, 0.0)
        gaze = (
            _step(gaze_code(g[0]), d.gaze[0], -127, 127, "gaze x") / GAZE_SCALE,
            _step(gaze_code(g[1]), d.gaze[1], -127, 127, "gaze y") / GAZE_SCALE,
        )
    if d.gaze_speed is not None:
        q = speed_code(full.gaze_speed if full.gaze_speed is not None else 0.0)
        gaze_speed = _step(q, d.gaze_speed, 0, 255, "gaze speed") / SPEED_SCALE
    if d.head is not None:
        h = full.head or (0.0, 0.0, 0.0)
        head = (
            float(_step(angle_code(h[0]), d.head[0], -127, 127, "head yaw")),
            float(_step(angle_code(h[1]), d.head[1], -127, 127, "head pitch")),
            float(_step(angle_code(h[2]), d.head[2], -127, 127, "head roll")),
        )
    if d.wrinkle is not None:
        q = wrinkle_code(full.wrinkle if full.wrinkle is not None else 0.0)
        wrinkle = _step(q, d.wrinkle, 0, 255, "wrinkle") / WEIGHT_SCALE
    return Fields(expressions, eyes, gaze, gaze_speed, head, wrinkle)


def delta_of(base: Fields, new: Fields) -> Delta | None:
    """``new`` (the fields an entry carries) as a Delta against the full state ``base``,
    or None when some field does not fit (a step beyond -8..7, other expression ids, none
    or more than two expressions): then the entry goes absolute."""
    full = DEFAULT_FIELDS.merge(base)

    def fits(*steps: int) -> bool:
        return all(DELTA_MIN <= x <= DELTA_MAX for x in steps)

    expressions = eyes = gaze = head = None
    gaze_speed = wrinkle = None
    if new.expressions is not None:
        old = expression_codes(full.expressions or ())
        cur = expression_codes(new.expressions)
        if not 1 <= len(cur) <= 2 or [e for e, _ in old] != [e for e, _ in cur]:
            return None
        expressions = tuple(q - oq for (_, q), (_, oq) in zip(cur, old, strict=True))
        if not fits(*expressions):
            return None
    if new.eyes is not None:
        eyes = (eyelid_code(new.eyes[0]), eyelid_code(new.eyes[1]))
    if new.gaze is not None:
        g = full.gaze or (0.0, 0.0)
        gaze = (gaze_code(new.gaze[0]) - gaze_code(g[0]), gaze_code(new.gaze[1]) - gaze_code(g[1]))
        if not fits(*gaze):
            return None
    if new.gaze_speed is not None:
        gaze_speed = speed_code(new.gaze_speed) - speed_code(full.gaze_speed or 0.0)
        if not fits(gaze_speed):
            return None
    if new.head is not None:
        h = full.head or (0.0, 0.0, 0.0)
        head = (
            angle_code(new.head[0]) - angle_code(h[0]),
            angle_code(new.head[1]) - angle_code(h[1]),
            angle_code(new.head[2]) - angle_code(h[2]),
        )
        if not fits(*head):
            return None
    if new.wrinkle is not None:
        wrinkle = wrinkle_code(new.wrinkle) - wrinkle_code(full.wrinkle or 0.0)
        if not fits(wrinkle):
            return None
    return Delta(expressions, eyes, gaze, gaze_speed, head, wrinkle)


def _quantise_entry(fields: Fields | Delta) -> Fields | Delta:
    return fields if isinstance(fields, Delta) else quantise_fields(fields)


def _entries(entries: tuple[AvatarEntry, ...]) -> tuple[AvatarEntry, ...]:
    return tuple(AvatarEntry(e.slot, _quantise_entry(e.fields)) for e in sorted(entries, key=_slot))


def _slot(x: AvatarEntry) -> int:
    return x.slot


T = TypeVar("T", bound=Fields | Message)


def quantise(msg: T) -> T:
    """``decode(encode(msg))`` without the bytes: values quantised, lists in wire order
    (entries, joins and leaves by ascending slot). Control messages come back unchanged."""
    return cast(T, _quantise(msg))


def _quantise(msg: Fields | Message) -> Fields | Message:
    if isinstance(msg, Fields):
        return quantise_fields(msg)
    if isinstance(msg, StateUpdate):
        return StateUpdate(msg.slot, quantise_fields(msg.fields))
    if isinstance(msg, RoomFrame):
        return RoomFrame(
            msg.epoch,
            msg.seq,
            _entries(msg.updates),
            tuple(sorted(msg.joins, key=lambda j: j.slot)),
            tuple(sorted(msg.leaves)),
        )
    if isinstance(msg, Snapshot):
        return Snapshot(
            msg.epoch,
            msg.seq,
            _entries(msg.entries),
            tuple(sorted(msg.members, key=lambda j: j.slot)),
        )
    return msg
