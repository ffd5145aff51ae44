"""Fitting a photo to the generic mesh (METHOD.txt 3.2): scale it by the ratio of
interpupillary distances against the reference face (or of eye-line-to-nose-tip
distances), level the eyes, crop away what is not face, then run the adjustment steps on
the default UVs. The output texture has the mesh's texture size, so a pixel maps to
texture coordinates by m = λ / μ, and masks made or given for the photo go through the
same transform, so one UV set serves the texture and every mask."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from PIL import Image

from mien_face.errors import FitError, ImageError
from mien_face.mesh import F64, Mesh, default_mesh
from mien_face.uvset import UVSet

MIN_IPD_PX = 12.0


@dataclass(frozen=True, eq=False)
class Placement:
    """The similarity transform from photo pixels to texture pixels.

    ``a`` is the complex scale-rotation and ``b`` the complex offset: t = a·p + b with
    points as complex numbers x + iy (y down)."""

    a: complex
    b: complex
    size: tuple[int, int]

    def to_texture(self, xy: F64) -> F64:
        z = self.a * (xy[..., 0] + 1j * xy[..., 1]) + self.b
        return np.stack([z.real, z.imag], axis=-1)

    def affine_data(self) -> tuple[float, float, float, float, float, float]:
        """PIL's AFFINE coefficients (texture -> photo, the inverse map)."""
        ai = 1 / self.a
        bi = -self.b / self.a
        return (ai.real, -ai.imag, bi.real, ai.imag, ai.real, bi.imag)

    @property
    def scale(self) -> float:
        return abs(self.a)

    def warp(self, im: Image.Image, fill: int | tuple[int, ...] = 0) -> Image.Image:
        return im.transform(
            self.size,
            Image.Transform.AFFINE,
            self.affine_data(),
            Image.Resampling.BICUBIC,
            fillcolor=fill,
        )


def parse_points(text: str, count: int, what: str) -> list[float]:
    """'X1,Y1,X2,Y2' -> floats, with an error that names ``what``."""
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise FitError(f"{what} must be {count} comma-separated numbers, not {text!r}") from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise FitError(f"{what} must be {count} comma-separated finite numbers, not {text!r}")
    return values


def order_pupils(pupils: list[float] | tuple[float, ...], size: tuple[int, int]) -> F64:
    """Four numbers in either order -> (2, 2): the subject's left (image right), then right.
    Checks both lie inside the photo and far enough apart."""
    p = np.asarray(pupils, dtype=np.float64).reshape(2, 2)
    w, h = size
    for x, y in p:
        if not (0 <= x < w and 0 <= y < h):
            raise FitError(
                f"pupil ({x:g}, {y:g}) lies outside the {w}×{h} photo", code="bad_pupils"
            )
    d = float(np.hypot(*(p[0] - p[1])))
    if d < MIN_IPD_PX:
        raise FitError(
            f"pupils are {d:.1f} px apart; at least {MIN_IPD_PX:g} px are needed", code="bad_pupils"
        )
    angle = math.degrees(math.atan2(abs(p[0, 1] - p[1, 1]), abs(p[0, 0] - p[1, 0])))
    if angle > 45:
        raise FitError(
            f"the eyes are tilted {angle:.0f}° from level; rotate the photo upright first",
            code="bad_pupils",
        )
    order = np.argsort(-p[:, 0])
    out: F64 = p[order]
    return out


def place(
    pupils_px: F64,
    mesh: Mesh | None = None,
    *,
    nose_px: F64 | None = None,
    scale_by: str = "ipd",
) -> Placement:
    """The transform that puts the photo's pupils where the mesh expects them.

    ``scale_by='ipd'`` scales by the interpupillary distance; ``'nose'`` by the
    eye-line-to-nose-tip distance (needs ``nose_px``), keeping the eye midpoint fixed.
    """
    mesh = mesh or default_mesh()
    tw, th = mesh.texture_size
    tex = mesh.pupil_uv_default * np.array([tw, th])  # subject's left, right
    p = pupils_px[:, 0] + 1j * pupils_px[:, 1]
    t = tex[:, 0] + 1j * tex[:, 1]
    a = (t[0] - t[1]) / (p[0] - p[1])
    if scale_by == "nose":
        if nose_px is None:
            raise FitError("scaling by the nose needs the nose tip (--nose X,Y)")
        mid = (p[0] + p[1]) / 2
        axis = (p[0] - p[1]) / abs(p[0] - p[1])
        n = complex(nose_px[0], nose_px[1]) - mid
        down = abs((n / axis).imag)  # distance of the nose tip from the eye line
        ref = float(mesh.vertices[mesh.nose_tip, 1] * -1) * (tw / (mesh.bbox[2] - mesh.bbox[0]))
        if down < 1:
            raise FitError("the nose tip lies on the eye line; cannot scale by it")
        a = (a / abs(a)) * (ref / down)
        b = (t[0] + t[1]) / 2 - a * mid
    elif scale_by == "ipd":
        b = t[1] - a * p[1]
    else:
        raise FitError(f"scale_by must be 'ipd' or 'nose', not {scale_by!r}")
    return Placement(a=complex(a), b=complex(b), size=(tw, th))


def fit_uvs(
    placement: Placement,
    mesh: Mesh | None = None,
    *,
    nose_px: F64 | None = None,
    pupils_px: F64 | None = None,
) -> UVSet:
    """Default UVs, then the method's adjustment order. With a nose tip: shift everything
    so the nose sits on the mesh's nose, shift the forehead/brow/eye strips back
    horizontally and fine-tune them vertically so the eyes stay on the pupils."""
    mesh = mesh or default_mesh()
    tw, th = mesh.texture_size
    uvs = UVSet.default(mesh)
    if pupils_px is not None:
        pupils_uv = placement.to_texture(pupils_px) / np.array([tw, th])
        ipd = float(np.hypot(*(pupils_uv[0] - pupils_uv[1]) * np.array([tw, th])))
        uvs = UVSet(
            uv=uvs.uv, ipd_uv=np.array([ipd / tw, ipd / th]), pupils_uv=pupils_uv, mesh=mesh.name
        )
    if nose_px is None:
        return uvs
    nose_uv = placement.to_texture(np.asarray(nose_px, dtype=np.float64)) / np.array([tw, th])
    if not (0 <= nose_uv[0] <= 1 and 0 <= nose_uv[1] <= 1):
        raise FitError("the nose tip falls outside the face crop", code="bad_nose")
    d = nose_uv - mesh.uv_default[mesh.nose_tip]
    if float(np.hypot(*(d / uvs.ipd_uv))) > 0.6:
        raise FitError(
            "the nose tip is implausibly far from where the pupils put it "
            f"({np.hypot(*(d / uvs.ipd_uv)):.2f} interpupillary distances)",
            code="bad_nose",
        )
    uvs = uvs.shift_all(d.tolist())
    upper = ("forehead", "brows", "eyes")
    for strip in upper:
        uvs = uvs.shift_strip(strip, [-float(d[0]), 0.0], mesh)
    upper_idx = sorted(int(v) for s in upper for v in mesh.strips[s])
    return uvs.nudge(upper_idx, [0.0, -float(d[1])]).clamped()


def border_colour(im: Image.Image) -> tuple[int, int, int]:
    """Median colour of the photo's border: the fill for texture beyond the photo."""
    a = np.asarray(im.convert("RGB"))
    edge = np.concatenate([a[0], a[-1], a[:, 0], a[:, -1]])
    med = np.median(edge, axis=0)
    return (int(med[0]), int(med[1]), int(med[2]))


def check_same_size(im: Image.Image, photo: Image.Image, what: str) -> None:
    if im.size != photo.size:
        raise ImageError(
            f"{what} is {im.size[0]}×{im.size[1]} but the photo is "
            f"{photo.size[0]}×{photo.size[1]}; it must have the photo's size",
            code="size_mismatch",
        )
