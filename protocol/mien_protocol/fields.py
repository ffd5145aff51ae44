"""The avatar's field table: one row per field (name, mask bit, components, wire code,
quantisation, delta form, animation columns and rate, default, the protocol version that
introduced it), and ``FieldCodec``, which derives from a table everything the codec, the
delta entries, quantisation and the clients do per field: encode, read, quantise, delta
steps and their application. Every per-field loop in mien is compiled from ``FIELDS`` at
import time (lookup tables per mask), so adding a field is one row here, its meaning in
the engine and its vectors. ``python -m mien_protocol.fields`` writes protocol/fields.json
and the JavaScript client's copy, client_web/fields.js (a test keeps all three equal).

Expressions are the one special row (``code = "pairs"``): a weight vector of (id, u8)
pairs whose count is in mask bits 0-1 (SPEC.md 4.1); the row describes them, the codec
keeps their special form."""

from __future__ import annotations

import json
import math
import struct
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

from .errors import LocalProtocolError, RemoteProtocolError

Code = Literal["pairs", "u4", "u8", "i8"]


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One field of an avatar's state, as the wire, quantisation and animation see it.

    A value is ``code / scale`` with the code in ``lo..hi``; ``components`` name its
    numbers (``()``: one plain number). ``u4`` packs two codes into one byte (low nibble
    first), ``i8`` and ``u8`` take a byte per component. In a delta entry each component
    is a nibble: a signed step against the receiver's code (``delta = "step"``) or the
    code itself (``"absolute"``, only for 4-bit codes). ``columns`` are the animation state
    columns (one per component; ``()``: no column), approached at the expression library's
    ``rate`` (``"field:NAME"``: at field NAME's per-avatar value instead)."""

    name: str
    bit: int
    components: tuple[str, ...]
    code: Code
    scale: int
    lo: int
    hi: int
    default: tuple[float, ...]
    version: int
    delta: Literal["step", "absolute"]
    columns: tuple[str, ...]
    rate: str
    label: str  # what a truncated read expects ("head pose")
    value_label: str  # what a value or quantisation error names ("head angle")
    range_label: str = ""  # what an out-of-range i8 code names ("gaze value")

    @property
    def width(self) -> int:
        """How many numbers the value holds."""
        return len(self.components) or 1

    @property
    def nbytes(self) -> int:
        """Payload bytes in an absolute entry (expressions: variable, 0 here)."""
        if self.code == "pairs":
            return 0
        return (self.width + 1) // 2 if self.code == "u4" else self.width

    @property
    def nibbles(self) -> int:
        """Nibbles in a delta entry (expressions: one per current weight, 0 here)."""
        return 0 if self.code == "pairs" else self.width

    def step_labels(self) -> tuple[str, ...]:
        """What a delta that does not apply names, per component ("head yaw")."""
        base = self.name.replace("_", " ")
        return tuple(f"{base} {c}" for c in self.components) if self.components else (base,)


def _row(name: str, bit: int, components: tuple[str, ...], code: Code, scale: int, lo: int,
         hi: int, default: tuple[float, ...], version: int, delta: Literal["step", "absolute"],
         columns: tuple[str, ...], rate: str, label: str, value_label: str,
         range_label: str = "") -> FieldSpec:  # fmt: skip
    return FieldSpec(name, bit, components, code, scale, lo, hi, default, version, delta,
                     columns, rate, label, value_label, range_label)  # fmt: skip


#: Mask bits 0-1 hold the expression form (0 absent, 1 or 2 pairs, 3 counted).
EXPR_FORM = 0x03
EXPR_COUNTED = 0x03
#: v3, RoomFrame entries only: the payload is delta nibbles (SPEC.md 4.4).
DELTA = 0x80
#: From v4 a field mask with bits above D is written as MASK_ESCAPE, then the mask as a
#: varint (SPEC.md 4.1); every mask that fits a byte stays that byte, as in v3.
MASK_ESCAPE_VERSION = 4
MASK_ESCAPE = 0x00
#: The gaze speed a receiver assumes until an avatar sends one (per second).
DEFAULT_GAZE_SPEED = 12.0

# fmt: off
#: The field table, in mask-bit order (the order of payload bytes and delta nibbles).
FIELDS: tuple[FieldSpec, ...] = (
    _row("expressions", EXPR_FORM, (), "pairs", 255, 1, 255, (), 1, "step",
         (), "expression", "expression weight", "expression weight"),
    _row("eyes", 0x04, ("left", "right"), "u4", 15, 0, 15, (0.0, 0.0), 1, "absolute",
         ("eye_L", "eye_R"), "eyelids", "eyelids", "eyelid"),
    _row("gaze", 0x08, ("x", "y"), "i8", 127, -127, 127, (0.0, 0.0), 1, "step",
         ("gaze_x", "gaze_y"), "field:gaze_speed", "gaze", "gaze", "gaze value"),
    _row("gaze_speed", 0x10, (), "u8", 4, 0, 255, (DEFAULT_GAZE_SPEED,), 1, "step",
         (), "", "gaze speed", "gaze speed"),
    _row("head", 0x20, ("yaw", "pitch", "roll"), "i8", 1, -127, 127, (0.0, 0.0, 0.0), 1,
         "step", ("yaw", "pitch", "roll"), "head", "head pose", "head angle", "head angle"),
    _row("wrinkle", 0x40, (), "u8", 255, 0, 255, (0.0,), 1, "step",
         ("wrinkle",), "wrinkle", "wrinkle", "wrinkle"),
    # v4: how far the mouth is open, 0 shut .. 1. Four bits like the eyelids (16 openings
    # read as smooth at tile size) and absolute in deltas, so a mouth that moves with
    # speech never forces an absolute entry; its bit is above D: an escaped mask (4.1).
    _row("mouth", 0x100, (), "u4", 15, 0, 15, (0.0,), 4, "absolute",
         ("mouth",), "eyelids", "mouth", "mouth"),
)
# fmt: on

NAMES: tuple[str, ...] = tuple(s.name for s in FIELDS)
#: The newest protocol version that added a field (4: the mouth). Every later version
#: carries exactly these fields, so only versions below it leave any out.
FIELDS_VERSION = max(s.version for s in FIELDS)


def spec(name: str, table: Sequence[FieldSpec] = FIELDS) -> FieldSpec:
    """The row called ``name``."""
    for s in table:
        if s.name == name:
            return s
    raise KeyError(name)


def check_table(table: Sequence[FieldSpec]) -> None:
    """Raise ValueError unless ``table`` is one a codec can be built from: expressions
    first, then one bit each above bits 0-1 (never DELTA's bit), ascending."""
    if not table or table[0].code != "pairs" or table[0].bit != EXPR_FORM:
        raise ValueError("the first row must be the expressions (bits 0-1)")
    prev = EXPR_FORM
    for s in table[1:]:
        if s.code == "pairs" or s.bit & (s.bit - 1) or s.bit <= prev or s.bit == DELTA:
            raise ValueError(f"field {s.name}: bit 0x{s.bit:x} is not a free single bit")
        if s.delta == "absolute" and s.code != "u4":
            raise ValueError(f"field {s.name}: only 4-bit codes can be absolute in a delta")
        if s.code == "u4" and not (s.lo >= 0 and s.hi <= 15):
            raise ValueError(f"field {s.name}: a 4-bit code is in 0..15")
        if len(s.default) != s.width or len(s.columns) not in (0, s.width):
            raise ValueError(f"field {s.name}: default or columns do not match its components")
        prev = s.bit


def code_of(x: float, scale: int, lo: int, hi: int, what: str) -> int:
    """``floor(x * scale + 0.5)`` clamped to ``lo..hi`` (JavaScript's Math.round, so both
    languages write the same bytes); LocalProtocolError for a non-finite ``x``."""
    if not math.isfinite(x):
        raise LocalProtocolError(f"{what} is not a finite number: {x!r}")
    q = math.floor(x * scale + 0.5)
    return lo if q < lo else hi if q > hi else q


class ByteReader(Protocol):
    """What the codec needs of ``wire.Reader``."""

    def u8(self, what: str) -> int: ...

    def take(self, n: int, what: str) -> bytes: ...


Value = Any  # a field's value: a float or a tuple of floats (expressions: pairs)


class DeltaMismatch(RemoteProtocolError):
    """A delta entry that does not apply to the state this receiver holds (a code out of
    range, another number of expressions): it has lost sync and resyncs (SPEC.md 4.4)."""


def _nibble(x: int, what: str) -> int:
    if type(x) is not int or not -8 <= x <= 7:
        raise LocalProtocolError(f"delta {what} {x!r} is not in -8..7")
    return x & 0x0F


def _step(base: int, d: int, lo: int, hi: int, what: str) -> int:
    q = base + d
    if not lo <= q <= hi:
        raise DeltaMismatch(f"{what} code {base} {d:+d} is out of {lo}..{hi}")
    return q


class _Field:
    """One row compiled into closures over plain locals (no per-message interpretation of
    the table: these run per field per message on the clients)."""

    __slots__ = (
        "abs_delta", "bit", "code", "codes", "decode_codes", "index", "labels", "n", "scalar",
        "spec",
    )  # fmt: skip

    def __init__(self, s: FieldSpec, index: int) -> None:
        self.spec = s
        self.index = index
        self.bit = s.bit
        self.abs_delta = s.delta == "absolute"
        self.labels = s.step_labels()
        scale, lo, hi, what = s.scale, s.lo, s.hi, s.value_label
        n = self.n = s.width
        scalar = self.scalar = not s.components
        floor, isfinite = math.floor, math.isfinite

        def code(x: float) -> int:
            # code_of, inlined: this runs for every number of every field sent
            if not isfinite(x):
                raise LocalProtocolError(f"{what} is not a finite number: {x!r}")
            q = floor(x * scale + 0.5)
            return lo if q < lo else hi if q > hi else q

        self.code = code
        if scalar:

            def codes(v: Value) -> list[int]:
                return [code(v)]

            def decode_codes(cs: Sequence[int]) -> Value:
                return cs[0] / scale

        else:

            def codes(v: Value) -> list[int]:
                if len(v) < n:
                    raise LocalProtocolError(f"{s.name} needs {n} numbers, not {len(v)}")
                return [code(v[k]) for k in range(n)]

            def decode_codes(cs: Sequence[int]) -> Value:
                return tuple([c / scale for c in cs])

        self.codes = codes
        self.decode_codes = decode_codes


def _compile(fields: Sequence[_Field]) -> tuple[Callable[..., int], Callable[..., None]]:
    """``(write_all, read_all)`` for ``fields`` as straight-line Python compiled from the
    table, as fast as the hand-written codec it replaces (a loop of closures per field
    was 1.6x slower): ``write_all(values, out) -> mask bits`` appends the present fields'
    codes; ``read_all(r, mask, vals)`` reads those ``mask`` carries into ``vals``."""
    ns: dict[str, Any] = {"Err": RemoteProtocolError}
    w = ["def write_all(values, out):", " mask = 0"]
    rd = ["def read_all(r, mask, vals):"]
    for f in fields:
        s, i, n = f.spec, f.index, f.n
        ns[f"code{i}"] = f.code
        xs = ["v"] if f.scalar else [f"v[{k}]" for k in range(n)]
        cs = [f"code{i}({x})" for x in xs]
        w += [f" v = values[{i}]", " if v is not None:", f"  mask |= {s.bit}"]
        rd += [f" if mask & {s.bit}:"]
        names = [f"c{k}" for k in range(n)]
        if s.code == "u4":
            packed = [f"{cs[k]} | {cs[k + 1]} << 4" if k + 1 < n else cs[k] for k in range(0, n, 2)]
            w += [f"  out.append({packed[0]})" if len(packed) == 1 else
                  f"  out += bytes(({', '.join(packed)},))"]  # fmt: skip
            if s.nbytes == 1:  # a byte: r.u8, cheaper than a one-byte slice
                rd += [f"  raw = (r.u8({s.label!r}),)"]
            else:
                rd += [f"  raw = r.take({s.nbytes}, {s.label!r})"]
            rd += [f"  {names[k]} = raw[{k // 2}] >> {4 * (k % 2)} & 15" for k in range(n)]
            if n % 2:  # one code in the last byte: its high nibble is padding, 0
                msg = f"non-canonical {s.label}: the pad nibble is not 0"
                rd += [f"  if raw[{n // 2}] >> 4:", f"   raise Err({msg!r})"]
        elif s.code == "i8":
            ns[f"pack{i}"] = struct.Struct(f"<{n}b").pack
            ns[f"unpack{i}"] = struct.Struct(f"<{n}b").unpack
            w += [f"  out += pack{i}({', '.join(cs)})"]
            rd += [f"  {', '.join(names)}, = unpack{i}(r.take({n}, {s.label!r}))"]
        elif n == 1:
            w += [f"  out.append({cs[0]})"]
            rd += [f"  c0 = r.u8({s.label!r})"]
        else:
            w += [f"  out += bytes(({', '.join(cs)},))"]
            rd += [f"  {', '.join(names)}, = r.take({n}, {s.label!r})"]
        full = {"u4": (0, 15), "u8": (0, 255), "i8": (-128, 127)}[s.code]
        if (s.lo, s.hi) != full:  # some codes of the byte are not valid values
            text = s.range_label if s.code == "i8" else f"{s.value_label} code"
            for c in names:
                rd += [
                    f"  if not {s.lo} <= {c} <= {s.hi}:",
                    f"   raise Err(f{text + ' {' + c + '} out of range ' + f'{s.lo}..{s.hi}'!r})",
                ]
        vals_ = [f"{c} / {s.scale}" for c in names]
        rd += [f"  vals[{i}] = {vals_[0] if f.scalar else '(' + ', '.join(vals_) + ',)'}"]
    w += [" return mask"]
    rd += [" return None"]
    exec("\n".join(w + rd), ns)
    return ns["write_all"], ns["read_all"]


class FieldCodec:
    """Everything per field, derived from one table: ``Values`` are sequences in table
    order with ``None`` for an absent field (``Fields`` and ``Delta`` are such sequences
    with names). Masks are ints (how they are written, a byte or escaped, is ``wire``'s)."""

    def __init__(self, table: Sequence[FieldSpec] = FIELDS) -> None:
        check_table(table)
        self.table = tuple(table)
        self.fields = tuple(_Field(s, i) for i, s in enumerate(self.table) if i)
        self.defaults: tuple[Value, ...] = tuple(
            () if s.code == "pairs" else (s.default[0] if not s.components else s.default)
            for s in self.table
        )
        self._plans: dict[int, tuple[_Field, ...]] = {}
        self._since = {f.spec.bit: f.spec.version for f in self.fields}
        self._bits: dict[int, int] = {}
        self._write_all, self._read_all = _compile(self.fields)

    # -- per-mask plans (the hot paths look these up instead of testing every bit) --------

    def plan(self, mask: int) -> tuple[_Field, ...]:
        """The non-expression fields ``mask`` carries, in payload order."""
        p = self._plans.get(mask)
        if p is None:
            p = self._plans[mask] = tuple(f for f in self.fields if mask & f.spec.bit)
        return p

    def bits(self, version: int) -> int:
        """The field-mask bits of the fields protocol ``version`` has (expression form
        included, DELTA not)."""
        b = self._bits.get(version)
        if b is None:  # once per version: every entry read asks
            b = self._bits[version] = EXPR_FORM | sum(
                bit for bit, v in self._since.items() if v <= version
            )
        return b

    def fixed_size(self, mask: int) -> int:
        """Payload bytes of the non-expression fields of ``mask``."""
        return sum(f.spec.nbytes for f in self.plan(mask))

    def delta_nibbles(self, mask: int) -> int:
        """How many nibbles a delta entry with ``mask`` carries."""
        return (mask & EXPR_FORM) + sum(f.spec.nibbles for f in self.plan(mask))

    # -- absolute entries -----------------------------------------------------------------

    def encode(
        self,
        values: Sequence[Value | None],
        expression_codes: Callable[[Any], list[tuple[int, int]]],
    ) -> tuple[int, bytes]:
        """The mask and payload of ``values`` (quantised here)."""
        mask = 0
        out = bytearray()
        expr = values[0]
        if expr is not None:
            pairs = expression_codes(expr)
            n = len(pairs)
            if n == 1 or n == 2:
                mask = n
            else:
                mask = EXPR_COUNTED
                out.append(n)
            for eid, q in pairs:
                out.append(eid)
                out.append(q)
        mask |= self._write_all(values, out)
        return mask, bytes(out)

    def read(self, r: ByteReader, mask: int) -> list[Value | None]:
        """The values of an entry with ``mask`` (expressions read by the caller: None)."""
        vals: list[Value | None] = [None] * len(self.table)
        self._read_all(r, mask, vals)
        return vals

    def quantise(self, values: Sequence[Value | None]) -> list[Value | None]:
        """``values`` as a receiver will see them (expressions left to the caller)."""
        out: list[Value | None] = list(values)
        for f in self.fields:
            v = values[f.index]
            if v is not None:
                out[f.index] = f.decode_codes(f.codes(v))
        return out

    # -- delta entries (SPEC.md 4.4) --------------------------------------------------------

    def encode_delta_nibbles(self, d: Sequence[Any]) -> tuple[int, list[int]]:
        """The mask bits and nibbles of the non-expression codes in ``d``."""
        mask = 0
        nib: list[int] = []
        for f in self.fields:
            v = d[f.index]
            if v is None:
                continue
            s = f.spec
            mask |= s.bit
            xs = (v,) if not s.components else v
            if len(xs) != s.width:
                raise LocalProtocolError(f"delta {s.name} must be {s.width} numbers, not {v!r}")
            for x in xs:
                if f.abs_delta:
                    if type(x) is not int or not s.lo <= x <= s.hi:
                        raise LocalProtocolError(
                            f"delta {s.value_label} code {x!r} is not in {s.lo}..{s.hi}"
                        )
                    nib.append(x)
                else:
                    nib.append(_nibble(x, s.name.replace("_", " ") + " step"))
        return mask, nib

    def read_delta_nibbles(self, it: Any, mask: int) -> list[Any]:
        """Delta codes from the nibble iterator ``it`` (expressions: None, the caller's)."""
        vals: list[Any] = [None] * len(self.table)
        for f in self.plan(mask):
            if f.abs_delta:
                xs = [next(it) for _ in range(f.spec.width)]
                for x in xs:
                    if not f.spec.lo <= x <= f.spec.hi:
                        raise RemoteProtocolError(
                            f"delta {f.spec.value_label} code {x} out of range"
                            f" {f.spec.lo}..{f.spec.hi}"
                        )
            else:
                xs = [(x - 16 if x > 7 else x) for x in (next(it) for _ in range(f.spec.width))]
            vals[f.index] = xs[0] if not f.spec.components else tuple(xs)
        return vals

    def apply_delta(self, full: Sequence[Value | None], d: Sequence[Any]) -> list[Value | None]:
        """The values delta codes ``d`` stand for on the full state ``full`` (expressions
        left to the caller). Raises DeltaMismatch when a code leaves its range."""
        out: list[Value | None] = [None] * len(self.table)
        for f in self.fields:
            dv = d[f.index]
            if dv is None:
                continue
            s = f.spec
            ds = (dv,) if not s.components else dv
            if f.abs_delta:
                cs = list(ds)
            else:
                base = full[f.index]
                bs = f.codes(self.defaults[f.index] if base is None else base)
                cs = [
                    _step(b, x, s.lo, s.hi, what)
                    for b, x, what in zip(bs, ds, f.labels, strict=True)
                ]
            out[f.index] = f.decode_codes(cs)
        return out

    def delta_of(
        self, full: Sequence[Value | None], new: Sequence[Value | None]
    ) -> list[Any] | None:
        """``new`` as delta codes against the full state ``full``, or None when a step
        does not fit in -8..7 (expressions left to the caller)."""
        out: list[Any] = [None] * len(self.table)
        for f in self.fields:
            v = new[f.index]
            if v is None:
                continue
            cs = f.codes(v)
            if not f.abs_delta:
                base = full[f.index]
                bs = f.codes(self.defaults[f.index] if base is None else base)
                cs = [c - b for c, b in zip(cs, bs, strict=True)]
                if any(not -8 <= x <= 7 for x in cs):
                    return None
            out[f.index] = cs[0] if not f.spec.components else tuple(cs)
        return out


#: The codec of the protocol's own table.
CODEC = FieldCodec(FIELDS)


# -- the JSON form (protocol/fields.json, client_web/fields.js) ------------------------------


def table_json(table: Sequence[FieldSpec] = FIELDS) -> dict[str, Any]:
    rows = []
    for s in table:
        row = asdict(s)
        row["components"] = list(s.components)
        row["default"] = list(s.default)
        row["columns"] = list(s.columns)
        rows.append(row)
    return {
        "format": (
            "mien avatar field table (protocol/mien_protocol/fields.py, SPEC.md 4.1): rows in "
            "mask-bit order. value = code / scale, code in lo..hi; code u4 (two per byte, low "
            "nibble first), u8, i8, or pairs (expressions: (id, u8) pairs, form in mask bits "
            "0-1). delta: step (signed nibble against the held code) or absolute (the code). "
            "columns: animation state columns; rate: the library rate key (field:NAME: "
            "that field's per-avatar value). version: the protocol version that added it."
        ),
        "expr_form": EXPR_FORM,
        "delta_bit": DELTA,
        "fields": rows,
    }


def table_from_json(doc: dict[str, Any]) -> tuple[FieldSpec, ...]:
    """The table a JSON document (``table_json``'s form) describes."""
    rows = []
    for row in doc["fields"]:
        row = dict(row)
        for k in ("components", "default", "columns"):
            row[k] = tuple(row[k])
        rows.append(FieldSpec(**row))
    check_table(rows)
    return tuple(rows)


def render_json(table: Sequence[FieldSpec] = FIELDS) -> str:
    """The table as JSON text, one row a line (what protocol/fields.json holds)."""
    doc = table_json(table)
    rows = ",\n".join("  " + json.dumps(r) for r in doc.pop("fields"))
    head = json.dumps(doc, indent=1)[:-2]  # without the closing "\n}"
    return f'{head},\n "fields": [\n{rows}\n ]\n}}\n'


def render_js(table: Sequence[FieldSpec] = FIELDS) -> str:
    """client_web/fields.js: the same JSON as an ES module, so the browser's codec has its
    table synchronously (the codec is synchronous; fetching JSON would make it async)."""
    return (
        "// Generated by `python -m mien_protocol.fields` from protocol/mien_protocol/fields.py\n"
        "// (the same table as protocol/fields.json); do not edit: a test keeps them equal.\n"
        f"export const TABLE = {render_json(table).rstrip()};\n"
    )


def main(argv: list[str] | None = None) -> int:
    root = Path(__file__).resolve().parents[2]
    (root / "protocol" / "fields.json").write_text(render_json())
    (root / "client_web" / "fields.js").write_text(render_js())
    print("wrote protocol/fields.json and client_web/fields.js", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
