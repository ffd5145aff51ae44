"""The camera and head pose as plain matrices (row-major numpy, column vectors), written
so the browser client computes the very same numbers: model = pose about a pivot behind
the face, then a perspective camera on the z axis framing the mesh."""

from __future__ import annotations

import math

import numpy as np

from mien_face.mesh import F64, Mesh


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> F64:
    f = 1.0 / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array(
        [
            [f / aspect, 0.0, 0.0, 0.0],
            [0.0, f, 0.0, 0.0],
            [0.0, 0.0, (far + near) / (near - far), 2.0 * far * near / (near - far)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def translate(x: float, y: float, z: float) -> F64:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> F64:
    """Yaw > 0 turns the nose to the viewer's right, pitch > 0 lifts it, roll > 0 tilts
    the head counter-clockwise as the viewer sees it. R = Rz(roll) · Rx(-pitch) · Ry(yaw)."""
    y, p, r = (math.radians(v) for v in (yaw_deg, -pitch_deg, roll_deg))
    ry = np.array(
        [
            [math.cos(y), 0, math.sin(y), 0],
            [0, 1, 0, 0],
            [-math.sin(y), 0, math.cos(y), 0],
            [0, 0, 0, 1],
        ],
        dtype=np.float64,
    )
    rx = np.array(
        [
            [1, 0, 0, 0],
            [0, math.cos(p), -math.sin(p), 0],
            [0, math.sin(p), math.cos(p), 0],
            [0, 0, 0, 1],
        ],
        dtype=np.float64,
    )
    rz = np.array(
        [
            [math.cos(r), -math.sin(r), 0, 0],
            [math.sin(r), math.cos(r), 0, 0],
            [0, 0, 1, 0],
            [0, 0, 0, 1],
        ],
        dtype=np.float64,
    )
    out: F64 = rz @ rx @ ry
    return out


def mvp(mesh: Mesh, head: tuple[float, float, float] | F64, aspect: float = 1.0) -> F64:
    """Projection · view · model for a head pose (yaw, pitch, roll in degrees)."""
    cam = mesh.camera
    cy, pz = cam["centre_y"], cam["pivot_z"]
    model = (
        translate(0.0, -cy, 0.0)
        @ translate(0, cy, pz)
        @ rotation(float(head[0]), float(head[1]), float(head[2]))
        @ translate(0, -cy, -pz)
    )
    view = translate(0.0, 0.0, -cam["distance"])
    proj = perspective(cam["fovy_deg"], aspect, 1.0, 20.0)
    out: F64 = proj @ view @ model
    return out


def to_pixels(mesh: Mesh, points: F64, head: tuple[float, float, float] | F64, size: int) -> F64:
    """Mesh-space points (K, 3) -> image pixels (K, 2), x right and y down, as drawn at
    ``size`` × ``size`` in ``head`` pose (useful to find a feature on a rendered frame)."""
    p = np.concatenate([points, np.ones((points.shape[0], 1))], axis=1) @ mvp(mesh, head).T
    ndc = p[:, :2] / p[:, 3:4]
    out: F64 = np.stack([(ndc[:, 0] + 1) * size / 2, (1 - ndc[:, 1]) * size / 2], axis=1)
    return out
