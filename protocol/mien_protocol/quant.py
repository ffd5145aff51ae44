"""Quantisation: the one place that turns field values into the small integers the wire
carries and back. Rounding is ``floor(x * scale + 0.5)`` (what JavaScript's ``Math.round``
does) followed by clamping to the field's range, so every implementation produces the
same bytes; ``quantise(msg)`` returns the message a receiver will decode from ``msg``."""

from __future__ import annotations

from collections.abc import Callable
from operator import attrgetter
from typing import Any, TypeVar, cast

from .errors import LocalProtocolError
from .fields import CODEC, FIELDS_VERSION, NAMES, code_of, spec
from .fields import DeltaMismatch as DeltaMismatch  # re-exported: its home is the table
from .messages import (
    DEFAULT_FIELDS,
    MAX_EXPRESSION_ID,
    PROTOCOL_VERSION,
    AvatarEntry,
    Delta,
    Fields,
    Message,
    RoomFrame,
    Snapshot,
    StateUpdate,
)

# The scales of the field table (mien_protocol.fields), by their old names.
WEIGHT_SCALE = spec("expressions").scale  # expression weight and wrinkle: u8, q / 255
EYELID_SCALE = spec("eyes").scale  # eyelid closure: 4 bits, value = q / 15
GAZE_SCALE = spec("gaze").scale  # gaze x, y: i8 in -127..127, value = q / 127
SPEED_SCALE = spec("gaze_speed").scale  # gaze speed: u8 in quarters per second, q / 4
ANGLE_MAX = spec("head").hi  # head yaw, pitch, roll: i8 in whole degrees, -127..127
MAX_WEIGHTS = 255  # nonzero expression weights per message (the count is a u8)


def _code(x: float, scale: int, lo: int, hi: int, what: str) -> int:
    return code_of(x, scale, lo, hi, what)


def _coder(name: str) -> Callable[[float], int]:
    s = spec(name)

    def code(x: float) -> int:
        return code_of(x, s.scale, s.lo, s.hi, s.value_label)

    code.__doc__ = f"A {s.value_label} value as its wire code (clamped to {s.lo}..{s.hi})."
    return code


def weight_code(w: float) -> int:
    """An expression weight (0..1, clamped) as u8."""
    return _code(w, WEIGHT_SCALE, 0, 255, "expression weight")


eyelid_code = _coder("eyes")
gaze_code = _coder("gaze")
speed_code = _coder("gaze_speed")
angle_code = _coder("head")
wrinkle_code = _coder("wrinkle")

#: The values of a Fields or Delta in table order (``Fields(*values)`` rebuilds one).
field_values: Callable[[Fields | Delta], tuple[Any, ...]] = attrgetter(*NAMES)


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


def quantise_fields(f: Fields, version: int = PROTOCOL_VERSION) -> Fields:
    """``f`` as a receiver of protocol ``version`` will see it: every value rounded to
    what the wire can carry, fields newer than the version left out."""
    vals = CODEC.quantise(field_values(f))
    if version < FIELDS_VERSION:
        for i, s in enumerate(CODEC.table):
            if s.version > version:
                vals[i] = None
    if f.expressions is not None:
        vals[0] = tuple((eid, q / WEIGHT_SCALE) for eid, q in expression_codes(f.expressions))
    return Fields(*vals)


DELTA_MIN, DELTA_MAX = -8, 7  # a signed nibble


def apply_delta(base: Fields, d: Delta) -> Fields:
    """The fields ``d`` stands for, applied to ``base`` (a full state, as decoded): only
    the fields ``d`` carries, as an absolute entry would carry them. Raises DeltaMismatch
    when it does not apply."""
    full = DEFAULT_FIELDS.merge(base)
    vals = CODEC.apply_delta(field_values(full), field_values(d))
    if d.expressions is not None:
        pairs = expression_codes(full.expressions or ())
        if len(pairs) != len(d.expressions):
            raise DeltaMismatch(
                f"delta for {len(d.expressions)} expression weight(s), the state has {len(pairs)}"
            )
        vals[0] = tuple(
            (eid, _step(q, dq, 1, 255, "expression weight") / WEIGHT_SCALE)
            for (eid, q), dq in zip(pairs, d.expressions, strict=True)
        )
    return Fields(*vals)


def _step(base: int, d: int, lo: int, hi: int, what: str) -> int:
    q = base + d
    if not lo <= q <= hi:
        raise DeltaMismatch(f"{what} code {base} {d:+d} is out of {lo}..{hi}")
    return q


def delta_of(base: Fields, new: Fields) -> Delta | None:
    """``new`` (the fields an entry carries) as a Delta against the full state ``base``,
    or None when some field does not fit (a step beyond -8..7, other expression ids, none
    or more than two expressions): then the entry goes absolute."""
    full = DEFAULT_FIELDS.merge(base)
    expressions: tuple[int, ...] | None = None
    if new.expressions is not None:
        old = expression_codes(full.expressions or ())
        cur = expression_codes(new.expressions)
        if not 1 <= len(cur) <= 2 or [e for e, _ in old] != [e for e, _ in cur]:
            return None
        expressions = tuple(q - oq for (_, q), (_, oq) in zip(cur, old, strict=True))
        if not all(DELTA_MIN <= x <= DELTA_MAX for x in expressions):
            return None
    vals = CODEC.delta_of(field_values(full), field_values(new))
    if vals is None:
        return None
    vals[0] = expressions
    return Delta(*vals)


def _quantise_entry(fields: Fields | Delta, version: int) -> Fields | Delta:
    if isinstance(fields, Delta):
        if version < FIELDS_VERSION:
            vals = list(field_values(fields))
            for i, s in enumerate(CODEC.table):
                if s.version > version:
                    vals[i] = None
            return Delta(*vals)
        return fields
    return quantise_fields(fields, version)


def _entries(entries: tuple[AvatarEntry, ...], version: int) -> tuple[AvatarEntry, ...]:
    return tuple(
        AvatarEntry(e.slot, _quantise_entry(e.fields, version)) for e in sorted(entries, key=_slot)
    )


def _slot(x: AvatarEntry) -> int:
    return x.slot


T = TypeVar("T", bound=Fields | Message)


def quantise(msg: T, version: int = PROTOCOL_VERSION) -> T:
    """``decode(encode(msg, version), version)`` without the bytes: values quantised,
    fields the version lacks left out, lists in wire order (entries, joins and leaves by
    ascending slot). Control messages come back unchanged."""
    return cast(T, _quantise(msg, version))


def _quantise(msg: Fields | Message, version: int) -> Fields | Message:
    if isinstance(msg, Fields):
        return quantise_fields(msg, version)
    if isinstance(msg, StateUpdate):
        return StateUpdate(msg.slot, quantise_fields(msg.fields, version))
    if isinstance(msg, RoomFrame):
        return RoomFrame(
            msg.epoch,
            msg.seq,
            _entries(msg.updates, version),
            tuple(sorted(msg.joins, key=lambda j: j.slot)),
            tuple(sorted(msg.leaves)),
        )
    if isinstance(msg, Snapshot):
        return Snapshot(
            msg.epoch,
            msg.seq,
            _entries(msg.entries, version),
            tuple(sorted(msg.members, key=lambda j: j.slot)),
        )
    return msg
