"""The generic face mesh as numpy arrays, loaded from protocol/face/mesh.json (the file
every client loads; mien_face.meshgen writes it)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mien_protocol.data import face_dir

F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]


@dataclass(frozen=True, eq=False)
class Mesh:
    """The mesh. ``vertices`` (V, 3) in mesh units (IPD = 1), ``uv_default`` (V, 2) with
    u right and v down over the texture, ``triangles`` (T, 3) counter-clockwise,
    ``groups`` name -> (indices (k,), weights (k,)), ``strips`` name -> indices."""

    name: str
    vertices: F64
    uv_default: F64
    triangles: I32
    eye_triangles: I32
    strips: dict[str, I32]
    rows: dict[str, I32]
    groups: dict[str, tuple[I32, F64]]
    control_points: dict[str, int]
    swell: F64
    nose_tip: int
    pupils: F64  # (2, 2): subject's left, right in mesh units
    bbox: tuple[float, float, float, float]
    texture_size: tuple[int, int]
    camera: dict[str, float]
    raw: dict[str, Any]

    @property
    def vertex_count(self) -> int:
        return int(self.vertices.shape[0])

    def to_uv(self, xy: F64) -> F64:
        """Mesh-plane points (..., 2) -> default texture coordinates (..., 2)."""
        x0, y0, x1, y1 = self.bbox
        out = np.empty_like(xy, dtype=np.float64)
        out[..., 0] = (xy[..., 0] - x0) / (x1 - x0)
        out[..., 1] = (y1 - xy[..., 1]) / (y1 - y0)
        return out

    @property
    def pupil_uv_default(self) -> F64:
        """(2, 2): where the default UVs expect the pupils (subject's left, right)."""
        return self.to_uv(self.pupils)

    @property
    def ipd_uv_default(self) -> F64:
        """(2,): the interpupillary distance in u and v units of the default mapping."""
        x0, y0, x1, y1 = self.bbox
        return np.array([1.0 / (x1 - x0), 1.0 / (y1 - y0)])


def from_dict(raw: dict[str, Any]) -> Mesh:
    """Build a Mesh from the parsed JSON."""
    return Mesh(
        name=str(raw["name"]),
        vertices=np.asarray(raw["vertices"], dtype=np.float64),
        uv_default=np.asarray(raw["uv_default"], dtype=np.float64),
        triangles=np.asarray(raw["triangles"], dtype=np.int32),
        eye_triangles=np.asarray(raw["eye_triangles"], dtype=np.int32),
        strips={k: np.asarray(v, dtype=np.int32) for k, v in raw["strips"].items()},
        rows={k: np.asarray(v, dtype=np.int32) for k, v in raw["rows"].items()},
        groups={
            k: (
                np.asarray([int(m[0]) for m in v], dtype=np.int32),
                np.asarray([float(m[1]) for m in v], dtype=np.float64),
            )
            for k, v in raw["groups"].items()
        },
        control_points={c["name"]: int(c["vertex"]) for c in raw["control_points"]},
        swell=np.asarray(raw["swell"], dtype=np.float64),
        nose_tip=int(raw["landmarks"]["nose_tip"]),
        pupils=np.asarray([raw["landmarks"]["pupil_L"], raw["landmarks"]["pupil_R"]], float),
        bbox=(
            float(raw["bbox"][0]),
            float(raw["bbox"][1]),
            float(raw["bbox"][2]),
            float(raw["bbox"][3]),
        ),
        texture_size=(int(raw["texture_size"][0]), int(raw["texture_size"][1])),
        camera={k: float(v) for k, v in raw["camera"].items()},
        raw=raw,
    )


def load(path: Path | None = None) -> Mesh:
    """Load the mesh from ``path`` (default protocol/face/mesh.json)."""
    if path is None:
        return default_mesh()
    return from_dict(json.loads(path.read_text()))


@lru_cache(maxsize=1)
def default_mesh() -> Mesh:
    """The shipped mesh, loaded once."""
    return from_dict(json.loads((face_dir() / "mesh.json").read_text()))
