"""Fitted UV sets: the texture coordinates that map one avatar's texture (and its masks,
which share the texture's size) onto the generic mesh, and the method's adjustment steps
(METHOD.txt 3.2.2): shift everything so the nose sits on the mesh's nose, shift whole
strips horizontally, fine-tune single vertices. A UV set is versioned JSON; ``from_json``
validates everything a user could send."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mien_face.errors import UVSetError
from mien_face.mesh import F64, Mesh, default_mesh

FORMAT = "mien-uvset"
VERSION = 1


@dataclass(frozen=True, eq=False)
class UVSet:
    """``uv`` (V, 2) in 0..1 (u right, v down); ``ipd_uv`` (2,) the interpupillary distance
    in u and v units (scales every cue); ``pupils_uv`` (2, 2) subject's left, right;
    ``steps`` the adjustments that produced ``uv`` from the defaults, in order."""

    uv: F64
    ipd_uv: F64
    pupils_uv: F64
    mesh: str = "mien-face-1"
    steps: tuple[dict[str, Any], ...] = field(default=())

    @classmethod
    def default(cls, mesh: Mesh | None = None) -> UVSet:
        mesh = mesh or default_mesh()
        return cls(
            uv=mesh.uv_default.copy(),
            ipd_uv=mesh.ipd_uv_default,
            pupils_uv=mesh.pupil_uv_default,
            mesh=mesh.name,
        )

    def _with(self, uv: F64, step: dict[str, Any]) -> UVSet:
        return replace(self, uv=uv, steps=(*self.steps, step))

    def clamped(self) -> UVSet:
        """Keep every coordinate on the texture (0..1), after a series of adjustments
        that may pass the edge on the way."""
        if ((self.uv >= 0) & (self.uv <= 1)).all():
            return self
        return self._with(np.clip(self.uv, 0.0, 1.0), {"op": "clamp"})

    def shift_all(self, by: Sequence[float]) -> UVSet:
        """Step 1: move every texture coordinate by (du, dv)."""
        d = _vec(by, "shift")
        return self._with(self.uv + d, {"op": "shift_all", "by": d.tolist()})

    def shift_strip(self, strip: str, by: Sequence[float], mesh: Mesh | None = None) -> UVSet:
        """Step 2: move one horizontal strip (e.g. 'eyes') as a unit."""
        mesh = mesh or default_mesh()
        if strip not in mesh.strips:
            raise UVSetError(f"unknown strip {strip!r} (strips: {', '.join(mesh.strips)})")
        d = _vec(by, "shift")
        uv = self.uv.copy()
        uv[mesh.strips[strip]] += d
        return self._with(uv, {"op": "shift_strip", "strip": strip, "by": d.tolist()})

    def nudge(self, vertices: Sequence[int], by: Sequence[float]) -> UVSet:
        """Step 3: fine-tune single texture coordinates."""
        idx = [int(v) for v in vertices]
        if any(not 0 <= v < self.uv.shape[0] for v in idx):
            raise UVSetError(f"vertex index out of range 0..{self.uv.shape[0] - 1}")
        d = _vec(by, "nudge")
        uv = self.uv.copy()
        uv[idx] += d
        return self._with(uv, {"op": "nudge", "vertices": idx, "by": d.tolist()})

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "mesh": self.mesh,
            "vertex_count": int(self.uv.shape[0]),
            "uv": [[round(float(u), 7), round(float(v), 7)] for u, v in self.uv],
            "ipd_uv": [round(float(c), 7) for c in self.ipd_uv],
            "pupils_uv": [[round(float(c), 7) for c in p] for p in self.pupils_uv],
            "steps": list(self.steps),
        }

    @classmethod
    def from_json(cls, obj: Any, mesh: Mesh | None = None) -> UVSet:
        """Validate a parsed UV set. Raises UVSetError naming the first problem."""
        mesh = mesh or default_mesh()
        if not isinstance(obj, dict):
            raise UVSetError("a UV set must be a JSON object")
        if obj.get("format") != FORMAT:
            raise UVSetError(f"not a UV set: 'format' must be {FORMAT!r}")
        if obj.get("version") != VERSION:
            raise UVSetError(f"unsupported UV set version {obj.get('version')!r} (known: 1)")
        if obj.get("mesh") != mesh.name:
            raise UVSetError(f"UV set is for mesh {obj.get('mesh')!r}, not {mesh.name!r}")
        uv = _points(obj.get("uv"), "uv")
        if uv.shape[0] != mesh.vertex_count or obj.get("vertex_count", uv.shape[0]) != uv.shape[0]:
            raise UVSetError(
                f"UV set has {uv.shape[0]} coordinates; the mesh has {mesh.vertex_count} vertices"
            )
        if (uv < 0).any() or (uv > 1).any():
            k = int(np.flatnonzero(((uv < 0) | (uv > 1)).any(axis=1))[0])
            raise UVSetError(f"uv[{k}] = {uv[k].tolist()} lies outside the texture (0..1)")
        ipd = _points([obj.get("ipd_uv")], "ipd_uv")[0]
        if not (ipd > 0.02).all() or not (ipd < 1.0).all():
            raise UVSetError(f"ipd_uv {ipd.tolist()} is implausible (each must be in 0.02..1)")
        pupils = _points(obj.get("pupils_uv"), "pupils_uv")
        if pupils.shape[0] != 2:
            raise UVSetError("pupils_uv must hold two points (subject's left, right)")
        steps = _steps(obj.get("steps", []), mesh)
        return cls(uv=uv, ipd_uv=ipd, pupils_uv=pupils, mesh=mesh.name, steps=steps)


#: A step's keys by op, as the adjustment methods above record them.
STEP_KEYS: dict[str, frozenset[str]] = {
    "shift_all": frozenset({"op", "by"}),
    "shift_strip": frozenset({"op", "strip", "by"}),
    "nudge": frozenset({"op", "vertices", "by"}),
    "clamp": frozenset({"op"}),
}
#: The most steps a UV set records (a no-click fit records about 150).
MAX_STEPS = 4096
#: A recorded move is within -1..1 of the texture; an editor's drag may pass the edge.
MAX_STEP = 2.0


def _steps(value: Any, mesh: Mesh) -> tuple[dict[str, Any], ...]:
    """Validate the record of adjustment steps: each one a known op with exactly its
    keys, finite moves, known strips and vertices (a record with NaN or Infinity would
    be served as JSON no browser parses)."""
    if not isinstance(value, list) or len(value) > MAX_STEPS:
        raise UVSetError(f"'steps' must be a list of at most {MAX_STEPS} objects")
    for k, step in enumerate(value):
        where = f"steps[{k}]"
        if not isinstance(step, dict):
            raise UVSetError(f"{where} must be an object")
        op = step.get("op")
        keys = STEP_KEYS.get(op) if isinstance(op, str) else None
        if keys is None:
            raise UVSetError(f"{where}: 'op' must be one of {', '.join(STEP_KEYS)}, not {op!r}")
        if set(step) != keys:
            raise UVSetError(f"{where}: a {op} step has exactly the keys {', '.join(sorted(keys))}")
        if "by" in keys:
            by = step["by"]
            if (
                not isinstance(by, list)
                or len(by) != 2
                or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in by)
                or not all(math.isfinite(c) and abs(c) <= MAX_STEP for c in by)
            ):
                raise UVSetError(
                    f"{where}: 'by' must be two finite numbers within -{MAX_STEP:g}..{MAX_STEP:g}"
                )
        strip = step.get("strip")
        if op == "shift_strip" and (not isinstance(strip, str) or strip not in mesh.strips):
            raise UVSetError(
                f"{where}: unknown strip {str(strip)[:64]!r} (strips: {', '.join(mesh.strips)})"
            )
        if op == "nudge":
            vs = step["vertices"]
            if not isinstance(vs, list) or not all(
                type(v) is int and 0 <= v < mesh.vertex_count for v in vs
            ):
                raise UVSetError(
                    f"{where}: 'vertices' must be a list of vertex indices "
                    f"0..{mesh.vertex_count - 1}"
                )
    return tuple(value)


def _vec(by: Sequence[float], what: str) -> F64:
    d = np.asarray(by, dtype=np.float64)
    if d.shape != (2,) or not np.isfinite(d).all() or (np.abs(d) > 1).any():
        raise UVSetError(f"{what} must be two finite numbers within -1..1")
    return d


def _points(value: Any, what: str) -> F64:
    if not isinstance(value, list) or not value:
        raise UVSetError(f"'{what}' must be a non-empty list of [u, v] pairs")
    for k, p in enumerate(value):
        if (
            not isinstance(p, list)
            or len(p) != 2
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
        ):
            raise UVSetError(f"{what}[{k}] must be a pair of numbers")
        if not all(math.isfinite(c) for c in p):
            raise UVSetError(f"{what}[{k}] = {p} is not finite")
    return np.asarray(value, dtype=np.float64)
