"""The expression library: motion cues per feature group (METHOD.txt table 3.1) and the
expressions built from them, loaded from protocol/face/expressions.json. Cue sizes are in
interpupillary distances, so one library serves every avatar; a user-defined expression is
a new combination of the stored cues (``with_expression``)."""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from mien_face.errors import ExpressionError
from mien_face.mesh import F64, Mesh, default_mesh
from mien_protocol.data import face_dir

BUILTIN = ("neutral", "melancholy", "surprise", "fear", "happy", "disgust", "anger", "cunning")
MAX_EXPRESSIONS = 256
_NAME = re.compile(r"^[a-z][a-z0-9_-]{0,31}$")


def _expand(group_moves: dict[str, Any], mesh: Mesh, where: str) -> F64:
    """Cue -> (V, 2) texture-coordinate displacement in IPD units (u right, v down)."""
    out = np.zeros((mesh.vertex_count, 2))
    for key, move in group_moves.items():
        if (
            not isinstance(move, list | tuple)
            or len(move) != 2
            or not all(isinstance(c, int | float) and math.isfinite(c) for c in move)
        ):
            raise ExpressionError(f"{where}: move of {key!r} must be two finite numbers")
        dx, dy = float(move[0]), float(move[1])
        sides = [(key[:-1] + "L", dx), (key[:-1] + "R", -dx)] if key.endswith("_*") else [(key, dx)]
        for group, sx in sides:
            if group not in mesh.groups:
                raise ExpressionError(f"{where}: unknown feature group {group!r}")
            idx, w = mesh.groups[group]
            # A visual move d is a texture-coordinate move -d (y up on the face, v down).
            out[idx, 0] += -sx * w
            out[idx, 1] += dy * w
    return out


@dataclass(frozen=True, eq=False)
class ExpressionLibrary:
    """Expressions in id order. ``displacement`` (E, V, 2) and ``eyelids`` (2, V, 2) are in
    IPD units (multiply by the avatar's IPD in uv units); ``swell``, ``wrinkle`` and
    ``mouth`` (how far each opens the mouth, 0..1) are (E,)."""

    raw: dict[str, Any]
    names: tuple[str, ...]
    displacement: F64
    eyelids: F64
    swell: F64
    wrinkle: F64
    mouth: F64
    crossfade: tuple[float, float]
    gaze_travel: tuple[float, float]
    gaze_speed: float
    rates: dict[str, float]
    version: str

    @property
    def count(self) -> int:
        return len(self.names)

    def id_of(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            known = ", ".join(self.names)
            raise ExpressionError(
                f"unknown expression {name!r} (known: {known})", code="unknown_expression"
            ) from None

    def weights(self, spec: dict[str, float]) -> F64:
        """{name: weight} -> (E,) weight vector; weights must lie in 0..1."""
        out = np.zeros(self.count)
        for name, w in spec.items():
            if not (isinstance(w, int | float) and math.isfinite(w) and 0.0 <= w <= 1.0):
                raise ExpressionError(f"weight of {name!r} must be within 0..1, not {w!r}")
            out[self.id_of(name)] = float(w)
        return out

    def with_expression(
        self,
        name: str,
        cues: dict[str, float],
        *,
        swell: float = 0.0,
        wrinkle: float = 0.0,
        mouth: float = 0.0,
        mesh: Mesh | None = None,
    ) -> ExpressionLibrary:
        """A new library with one more expression made of existing cues (cue -> amount)."""
        return self.with_expressions([(name, cues, swell, wrinkle, mouth)], mesh=mesh)

    def with_expressions(
        self,
        items: Iterable[tuple[str, dict[str, float], float, float, float]],
        *,
        mesh: Mesh | None = None,
    ) -> ExpressionLibrary:
        """A new library with more expressions, each (name, cues, swell, wrinkle, mouth),
        appended in order and compiled once (a server's whole custom library at a time)."""
        raw = copy.deepcopy(self.raw)
        names = set(self.names)
        for name, cues, swell, wrinkle, mouth in items:
            if not _NAME.match(name):
                raise ExpressionError(
                    f"expression name {name!r} must be 1-32 of a-z, 0-9, '_' or '-', "
                    "starting with a letter"
                )
            if name in names:
                raise ExpressionError(f"expression {name!r} already exists", code="duplicate")
            if len(names) >= MAX_EXPRESSIONS:
                raise ExpressionError(f"the library is full ({MAX_EXPRESSIONS} expressions)")
            raw["expressions"].append(
                {
                    "id": len(names),
                    "name": name,
                    "cues": dict(cues),
                    "swell": swell,
                    "wrinkle": wrinkle,
                    "mouth": mouth,
                }
            )
            names.add(name)
        return from_dict(raw, mesh)

    def to_json(self) -> str:
        return json.dumps(self.raw, sort_keys=True, separators=(",", ":"))


def _amount(value: Any, what: str, lo: float, hi: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
        raise ExpressionError(f"{what} must be a number within {lo}..{hi}, not {value!r}")
    return float(value)


def from_dict(raw: dict[str, Any], mesh: Mesh | None = None) -> ExpressionLibrary:
    """Validate and compile a library dict (the JSON of protocol/face/expressions.json)."""
    mesh = mesh or default_mesh()
    try:
        cues_raw = raw["cues"]
        exprs = raw["expressions"]
        lids = raw["eyelids"]
    except (KeyError, TypeError) as e:
        raise ExpressionError(f"expression library lacks {e}") from None
    if not isinstance(cues_raw, dict) or not isinstance(exprs, list):
        raise ExpressionError("expression library: 'cues' must be an object, 'expressions' a list")
    cues = {name: _expand(moves, mesh, f"cue {name!r}") for name, moves in cues_raw.items()}
    names: list[str] = []
    disp, swell, wrinkle, mouth = [], [], [], []
    for k, ex in enumerate(exprs):
        if not isinstance(ex, dict) or ex.get("id") != k or not isinstance(ex.get("name"), str):
            raise ExpressionError(f"expression #{k} must be an object with id {k} and a name")
        if ex["name"] in names:
            raise ExpressionError(f"expression {ex['name']!r} is defined twice")
        d = np.zeros((mesh.vertex_count, 2))
        for cue, amount in dict(ex.get("cues", {})).items():
            if cue not in cues:
                raise ExpressionError(
                    f"expression {ex['name']!r}: unknown cue {cue!r} (known: {', '.join(cues)})"
                )
            d += _amount(amount, f"amount of cue {cue!r}", -2.0, 2.0) * cues[cue]
        names.append(ex["name"])
        disp.append(d)
        swell.append(_amount(ex.get("swell", 0.0), "swell", 0.0, 2.0))
        wrinkle.append(_amount(ex.get("wrinkle", 0.0), "wrinkle", 0.0, 1.0))
        mouth.append(_amount(ex.get("mouth", 0.0), "mouth", 0.0, 1.0))
    if tuple(names[: len(BUILTIN)]) != BUILTIN:
        raise ExpressionError(f"the first expressions must be the built-ins {BUILTIN}")
    eyelids = np.stack([_expand(lids[s], mesh, f"eyelids {s}") for s in ("L", "R")])
    canonical = json.dumps(raw, sort_keys=True, separators=(",", ":")).encode()
    return ExpressionLibrary(
        raw=raw,
        names=tuple(names),
        displacement=np.stack(disp),
        eyelids=eyelids,
        swell=np.asarray(swell),
        wrinkle=np.asarray(wrinkle),
        mouth=np.asarray(mouth),
        crossfade=(float(lids["crossfade"][0]), float(lids["crossfade"][1])),
        gaze_travel=(float(raw["gaze"]["travel"][0]), float(raw["gaze"]["travel"][1])),
        gaze_speed=float(raw["gaze"]["default_speed"]),
        rates={k: float(v) for k, v in raw["rates"].items()},
        version=hashlib.sha256(canonical).hexdigest()[:16],
    )


def load(path: Path | None = None) -> ExpressionLibrary:
    if path is None:
        return default_library()
    return from_dict(json.loads(path.read_text()))


@lru_cache(maxsize=1)
def default_library() -> ExpressionLibrary:
    """The shipped library (protocol/face/expressions.json), loaded once."""
    return from_dict(json.loads((face_dir() / "expressions.json").read_text()))


def parse_expression_arg(arg: str, lib: ExpressionLibrary) -> tuple[str, float]:
    """'happy' or 'happy=0.6' -> (name, weight), validated against the library."""
    name, _, w = arg.partition("=")
    weight = 1.0
    if w:
        try:
            weight = float(w)
        except ValueError:
            raise ExpressionError(f"weight in {arg!r} is not a number") from None
    if not (math.isfinite(weight) and 0.0 <= weight <= 1.0):
        raise ExpressionError(f"weight in {arg!r} must be within 0..1")
    lib.id_of(name)
    return name, weight
