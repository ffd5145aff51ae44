"""The eye layers of an avatar, in texture space (METHOD.txt 3.4): the pupil mask cuts the
iris out of the photo into the pupil layer; the hole mask makes the face layer transparent
over the eyeball so the pupil layer shows through. When the user gives no masks they are
made from the pupil positions, sized by the interpupillary distance. Also synthesises the
eyes-closed image (lids painted from the skin above and below each eye) for photos that
come without one."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageFilter

from mien_face.mesh import F64

# Sizes relative to the interpupillary distance (an adult iris is ~11.7 mm, IPD ~63 mm).
IRIS_RADIUS = 0.095
HOLE_AXES = (0.205, 0.075)
LID_AXES = (0.27, 0.115)


def _ellipse(shape: tuple[int, int], centre: F64, axes: tuple[float, float], feather: float) -> F64:
    """(H, W) coverage in 0..1 of an axis-aligned ellipse with a soft edge of ``feather``
    pixels."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    r = np.sqrt(((xx - centre[0]) / axes[0]) ** 2 + ((yy - centre[1]) / axes[1]) ** 2)
    edge = feather / max(min(axes), 1.0)
    out: F64 = np.clip((1.0 - r) / max(edge, 1e-6) + 0.5, 0.0, 1.0)
    return out


def synth_hole_mask(size: tuple[int, int], pupils_px: F64, ipd_px: float) -> Image.Image:
    """White over each eyeball (an ellipse around the pupil)."""
    w, h = size
    cover = np.zeros((h, w))
    axes = (HOLE_AXES[0] * ipd_px, HOLE_AXES[1] * ipd_px)
    for p in pupils_px:
        cover = np.maximum(cover, _ellipse((h, w), p, axes, 1.5))
    return Image.fromarray((cover * 255 + 0.5).astype(np.uint8), "L")


def synth_pupil_mask(size: tuple[int, int], pupils_px: F64, ipd_px: float) -> Image.Image:
    """White over each iris (a disc around the pupil, clipped to the eye opening)."""
    w, h = size
    cover = np.zeros((h, w))
    r = IRIS_RADIUS * ipd_px
    opening = (HOLE_AXES[0] * ipd_px * 1.1, HOLE_AXES[1] * ipd_px * 1.25)
    for p in pupils_px:
        disc = _ellipse((h, w), p, (r, r), 1.0) * _ellipse((h, w), p, opening, 1.0)
        cover = np.maximum(cover, disc)
    return Image.fromarray((cover * 255 + 0.5).astype(np.uint8), "L")


def pupil_layer(texture: Image.Image, pupil_mask: Image.Image) -> Image.Image:
    """The moving part of the pupil layer: the iris, alpha = the pupil mask."""
    rgba = texture.convert("RGB").copy()
    rgba.putalpha(pupil_mask.convert("L"))
    return rgba


def eyeball_layer(texture: Image.Image, pupil_mask: Image.Image) -> Image.Image:
    """The still part of the pupil layer: the photo with the iris painted out, row by row,
    from the white of the eye on either side, so a moved iris uncovers sclera that looks
    like this person's, corners and shading included."""
    rgb = np.asarray(texture.convert("RGB")).astype(np.float64)
    grown = pupil_mask.convert("L").filter(ImageFilter.MaxFilter(5))
    pm = np.asarray(grown).astype(np.float64) / 255.0
    inside = pm > 0.05
    out = rgb.copy()
    for y in np.flatnonzero(inside.any(axis=1)):
        row = inside[y]
        xs = np.flatnonzero(row)
        # Runs of iris pixels on this row, each filled from its two neighbours.
        breaks = np.flatnonzero(np.diff(xs) > 1)
        starts = np.concatenate([[xs[0]], xs[breaks + 1]])
        ends = np.concatenate([xs[breaks], [xs[-1]]])
        for a, b in zip(starts, ends, strict=True):
            left = rgb[y, max(a - 3, 0) : max(a - 1, 1)].mean(axis=0)
            right = rgb[y, b + 2 : b + 4].mean(axis=0) if b + 3 < rgb.shape[1] else left
            t = np.linspace(0.0, 1.0, b - a + 1)[:, None]
            out[y, a : b + 1] = left * (1 - t) + right * t
    blurred = Image.fromarray(np.clip(out + 0.5, 0, 255).astype(np.uint8), "RGB").filter(
        ImageFilter.GaussianBlur(1.5)
    )
    soft = np.asarray(blurred).astype(np.float64)
    out = out * (1 - pm[..., None]) + soft * pm[..., None]
    return Image.fromarray(np.clip(out + 0.5, 0, 255).astype(np.uint8), "RGB")


def face_layer(texture: Image.Image, hole_mask: Image.Image) -> Image.Image:
    """The face texture with alpha 0 over the holes."""
    rgba = texture.convert("RGB").copy()
    alpha = Image.eval(hole_mask, lambda v: 255 - v)
    rgba.putalpha(alpha)
    return rgba


def synth_eyes_closed(texture: Image.Image, pupils_px: F64, ipd_px: float) -> Image.Image:
    """Paint closed lids over both eyes: inside an ellipse around each eye the colour is
    interpolated, column by column, from the skin just above to the skin just below, then
    a soft lash line and lid crease are drawn and the patch is feathered into the photo."""
    rgb = np.asarray(texture.convert("RGB")).astype(np.float64)
    h, w, _ = rgb.shape
    out = rgb.copy()
    ax, ay = LID_AXES[0] * ipd_px, LID_AXES[1] * ipd_px
    smooth = np.asarray(texture.convert("RGB").filter(ImageFilter.GaussianBlur(2.0))).astype(float)
    for cx, cy in pupils_px:
        x0, x1 = max(int(cx - ax), 0), min(int(cx + ax) + 1, w)
        cover = _ellipse((h, w), np.array([cx, cy]), (ax, ay), 0.2 * ay)
        patch = out.copy()
        for x in range(x0, x1):
            dx = (x - cx) / ax
            if abs(dx) >= 1:
                continue
            half = ay * np.sqrt(1 - dx * dx)
            top, bot = int(cy - half) - 2, int(cy + half) + 2
            if top < 0 or bot >= h:
                continue
            c_top = smooth[max(top - 2, 0) : top + 1, x].mean(axis=0)
            c_bot = smooth[bot : min(bot + 3, h), x].mean(axis=0)
            ys = np.arange(top, bot + 1)
            t = ((ys - top) / max(bot - top, 1))[:, None]
            # The closed lid is mostly upper-lid skin: bias toward the colour above.
            t = t**1.6
            col = c_top * (1 - t) + c_bot * t
            # Lash line along the lower third, darkest at the middle of the eye.
            lash_y = cy + 0.35 * half
            lash = np.exp(-(((ys - lash_y) / max(0.012 * ipd_px, 0.8)) ** 2))
            col *= (1 - 0.6 * lash * (1 - dx * dx) ** 0.35)[:, None]
            # A faint crease above.
            crease = np.exp(-(((ys - (cy - 0.55 * half)) / max(0.02 * ipd_px, 0.8)) ** 2))
            col *= (1 - 0.05 * crease * (1 - dx * dx))[:, None]
            patch[top : bot + 1, x] = col
        out = out * (1 - cover[..., None]) + patch * cover[..., None]
    return Image.fromarray(np.clip(out + 0.5, 0, 255).astype(np.uint8), "RGB")
