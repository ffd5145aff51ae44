"""Avatar bundles: everything the server keeps and every client draws for one avatar —
face layer (texture.png, alpha 0 over the eyeballs), eyes-closed image, pupil layer, the
two masks, an optional wrinkle image, an optional open-mouth photo (its mouth region is
the open mouth's interior), the fitted UV set and avatar.json. ``make_bundle``
runs the whole fit; ``Bundle.write`` is atomic (a temporary folder renamed into place), so
a failed fit never leaves a partial bundle."""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image

from mien_face import masks
from mien_face.avatar_meta import FORMAT, VERSION, parse_avatar_json
from mien_face.backdrop import make_backdrop
from mien_face.errors import BundleError, ImageError, UVSetError
from mien_face.fitting import (
    border_colour,
    check_same_size,
    fit_uvs,
    fit_uvs_to_landmarks,
    order_pupils,
    place,
)
from mien_face.images import encode_png, load_image
from mien_face.mesh import F64, Mesh, default_mesh
from mien_face.uvset import UVSet
from mien_face.wrinkles import synth_wrinkles
from mien_protocol import safejson

if TYPE_CHECKING:
    from mien_face.landmarks import FaceLandmarks

__all__ = [
    "FORMAT",
    "IMAGE_FILES",
    "OPTIONAL_FILES",
    "VERSION",
    "Bundle",
    "make_bundle",
    "parse_uvset_json",
]
#: uvset.json nests 3 deep (uv > pair, steps > step > by)
UVSET_MAX_DEPTH = 8
IMAGE_FILES = (
    "texture.png",
    "closed.png",
    "pupil.png",
    "eyeball.png",
    "pupil_mask.png",
    "hole_mask.png",
)
OPTIONAL_FILES = ("wrinkles.png", "backdrop.png", "mouth_open.png")


@dataclass(frozen=True, eq=False)
class Bundle:
    texture: Image.Image  # RGBA face layer
    closed: Image.Image  # RGB eyes-closed face
    pupil: Image.Image  # RGBA iris (alpha = pupil mask), moved by gaze
    eyeball: Image.Image  # RGB photo with the iris painted out, still
    pupil_mask: Image.Image  # L
    hole_mask: Image.Image  # L
    uvset: UVSet
    meta: dict[str, Any] = field(default_factory=dict)
    wrinkles: Image.Image | None = None  # RGBA skin folds
    backdrop: Image.Image | None = None  # RGB surroundings, face filled in (backdrop.py)
    mouth_open: Image.Image | None = None  # RGB same face, mouth open: the mouth's interior

    def files(self) -> dict[str, bytes]:
        """File name -> bytes, avatar.json last (it lists the others' hashes)."""
        out = {
            "texture.png": encode_png(self.texture),
            "closed.png": encode_png(self.closed),
            "pupil.png": encode_png(self.pupil),
            "eyeball.png": encode_png(self.eyeball),
            "pupil_mask.png": encode_png(self.pupil_mask),
            "hole_mask.png": encode_png(self.hole_mask),
            "uvset.json": (safejson.dumps(self.uvset.to_json(), indent=1) + "\n").encode(),
        }
        if self.wrinkles is not None:
            out["wrinkles.png"] = encode_png(self.wrinkles)
        if self.backdrop is not None:
            out["backdrop.png"] = encode_png(self.backdrop)
        if self.mouth_open is not None:
            out["mouth_open.png"] = encode_png(self.mouth_open)
        meta = dict(self.meta)
        meta.update(
            format=FORMAT,
            version=VERSION,
            mesh=self.uvset.mesh,
            texture_size=list(self.texture.size),
            files={k: hashlib.sha256(v).hexdigest() for k, v in out.items()},
        )
        out["avatar.json"] = (safejson.dumps(meta, indent=1, sort_keys=True) + "\n").encode()
        return out

    def write(self, directory: Path, *, force: bool = False) -> None:
        """Write the bundle to ``directory`` atomically. Refuses a non-empty folder that is
        not a bundle; replaces an existing bundle only with ``force``."""
        directory = Path(directory)
        if directory.exists():
            if not directory.is_dir():
                raise BundleError(f"{directory} exists and is not a folder")
            if any(directory.iterdir()):
                if not force:
                    raise BundleError(f"{directory} is not empty (use --force to replace it)")
                if not (directory / "avatar.json").exists():
                    raise BundleError(f"{directory} is not an avatar bundle; not replacing it")
        files = self.files()
        directory.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".mien-", dir=directory.parent))
        try:
            for name, data in files.items():
                with open(tmp / name, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
            if directory.exists():
                old = directory.with_name(directory.name + ".old-" + tmp.name[-6:])
                directory.rename(old)
                tmp.rename(directory)
                shutil.rmtree(old, ignore_errors=True)
            else:
                tmp.rename(directory)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    @classmethod
    def from_files(cls, files: dict[str, bytes], mesh: Mesh | None = None) -> Bundle:
        """Validate and load a bundle given as file name -> bytes."""
        mesh = mesh or default_mesh()
        missing = [n for n in (*IMAGE_FILES, "uvset.json", "avatar.json") if n not in files]
        if missing:
            raise BundleError(f"avatar bundle lacks {', '.join(missing)}")
        meta = parse_avatar_json(files["avatar.json"])  # the whole schema, or BundleError
        uvset = parse_uvset_json(files["uvset.json"], mesh)
        if meta.get("mesh", uvset.mesh) != uvset.mesh:
            raise BundleError(
                f"avatar.json names mesh {meta['mesh']!r}; uvset.json is for {uvset.mesh!r}"
            )
        modes = {
            "texture.png": "RGBA",
            "closed.png": "RGB",
            "pupil.png": "RGBA",
            "eyeball.png": "RGB",
            "pupil_mask.png": "L",
            "hole_mask.png": "L",
            "wrinkles.png": "RGBA",
            "backdrop.png": "RGB",
            "mouth_open.png": "RGB",
        }
        ims: dict[str, Image.Image] = {}
        for name in (*IMAGE_FILES, *OPTIONAL_FILES):
            if name in files:
                ims[name] = load_image(files[name], what=name, mode=modes[name])
        size = ims["texture.png"].size
        if tuple(meta.get("texture_size", size)) != size:
            raise BundleError(
                f"avatar.json gives texture_size {meta['texture_size']}; texture.png is "
                f"{size[0]}×{size[1]}"
            )
        for name, im in ims.items():
            if im.size != size:
                raise ImageError(
                    f"{name} is {im.size[0]}×{im.size[1]}; the texture is {size[0]}×{size[1]}",
                    code="size_mismatch",
                )
        return cls(
            texture=ims["texture.png"],
            closed=ims["closed.png"],
            pupil=ims["pupil.png"],
            eyeball=ims["eyeball.png"],
            pupil_mask=ims["pupil_mask.png"],
            hole_mask=ims["hole_mask.png"],
            uvset=uvset,
            meta=meta,
            wrinkles=ims.get("wrinkles.png"),
            backdrop=ims.get("backdrop.png"),
            mouth_open=ims.get("mouth_open.png"),
        )

    @classmethod
    def read(cls, directory: Path, mesh: Mesh | None = None) -> Bundle:
        directory = Path(directory)
        if not (directory / "avatar.json").is_file():
            raise BundleError(f"{directory} is not an avatar bundle (no avatar.json)")
        files = {
            p.name: p.read_bytes()
            for p in directory.iterdir()
            if p.name in (*IMAGE_FILES, *OPTIONAL_FILES, "uvset.json", "avatar.json")
        }
        return cls.from_files(files, mesh)


def parse_uvset_json(data: bytes, mesh: Mesh | None = None) -> UVSet:
    """A bundle's uvset.json -> its UV set: BundleError when it is not JSON (or nests
    deeper than UVSET_MAX_DEPTH, or holds NaN/Infinity), UVSetError when it is no valid
    UV set for ``mesh``."""
    try:
        raw = safejson.loads(data, max_depth=UVSET_MAX_DEPTH)
    except ValueError as e:  # also UnicodeDecodeError and the depth/NaN refusals
        raise BundleError(f"uvset.json is not valid JSON: {e}") from None
    return UVSet.from_json(raw, mesh or default_mesh())


def make_bundle(
    photo: Image.Image,
    pupils: list[float] | tuple[float, ...],
    *,
    nose: tuple[float, float] | None = None,
    eyes_closed: Image.Image | None = None,
    pupil_mask: Image.Image | None = None,
    hole_mask: Image.Image | None = None,
    wrinkles: Image.Image | None = None,
    mouth_open: Image.Image | None = None,
    scale_by: str = "ipd",
    name: str = "avatar",
    mesh: Mesh | None = None,
    landmarks: FaceLandmarks | None = None,
) -> Bundle:
    """Fit ``photo`` (RGB) with pupils (x1, y1, x2, y2 in photo pixels, either order).

    Given masks, the eyes-closed and the mouth-open photo must have the photo's size;
    they are warped with the same transform. Missing masks and eyes-closed image are synthesised.
    With ``landmarks`` (mien_face.landmarks.find_landmarks) the UVs are put on every
    landmark instead of on the pupils and nose alone.
    """
    mesh = mesh or default_mesh()
    pupils_px = order_pupils(pupils, photo.size)
    nose_px: F64 | None = None
    if nose is not None:
        nose_px = np.asarray(nose, dtype=np.float64)
        w, h = photo.size
        if not (0 <= nose_px[0] < w and 0 <= nose_px[1] < h):
            raise UVSetError(
                f"nose ({nose_px[0]:g}, {nose_px[1]:g}) lies outside the {w}×{h} photo",
                code="bad_nose",
            )
    for im, what in (
        (eyes_closed, "eyes-closed photo"),
        (pupil_mask, "pupil mask"),
        (hole_mask, "hole mask"),
        (wrinkles, "wrinkle image"),
        (mouth_open, "mouth-open photo"),
    ):
        if im is not None:
            check_same_size(im, photo, what)
    placement = place(pupils_px, mesh, nose_px=nose_px, scale_by=scale_by)
    if landmarks is not None:
        uvset = fit_uvs_to_landmarks(placement, landmarks.points, landmarks.outline, mesh)
    else:
        uvset = fit_uvs(placement, mesh, nose_px=nose_px, pupils_px=pupils_px)
    fill = border_colour(photo)
    texture = placement.warp(photo.convert("RGB"), fill)
    tw, th = mesh.texture_size
    pupils_tex = uvset.pupils_uv * np.array([tw, th])
    ipd_px = float(uvset.ipd_uv[0] * tw)
    size = (tw, th)
    hole = (
        placement.warp(hole_mask.convert("L"))
        if hole_mask is not None
        else masks.synth_hole_mask(size, pupils_tex, ipd_px)
    )
    pmask = (
        placement.warp(pupil_mask.convert("L"))
        if pupil_mask is not None
        else masks.synth_pupil_mask(size, pupils_tex, ipd_px)
    )
    if eyes_closed is not None:
        closed = placement.warp(eyes_closed.convert("RGB"), fill)
    else:
        closed = masks.synth_eyes_closed(texture, pupils_tex, ipd_px)
    wr = (
        placement.warp(wrinkles.convert("RGBA"))
        if wrinkles is not None
        else synth_wrinkles(texture, uvset.uv, uvset.ipd_uv, mesh)
    )
    meta = {
        "name": name,
        "source": {
            "photo_size": list(photo.size),
            "pupils_px": pupils_px.round(2).tolist(),
            "nose_px": None if nose_px is None else nose_px.round(2).tolist(),
            "scale_by": scale_by,
            "landmarks": "found" if landmarks is not None else "none",
            "scale": round(placement.scale, 6),
            "eyes_closed": "given" if eyes_closed is not None else "synthesised",
            "pupil_mask": "given" if pupil_mask is not None else "synthesised",
            "hole_mask": "given" if hole_mask is not None else "synthesised",
            "wrinkles": "given" if wrinkles is not None else "synthesised",
            "mouth_open": "given" if mouth_open is not None else "synthesised",
        },
    }
    return Bundle(
        texture=masks.face_layer(texture, hole),
        closed=closed,
        pupil=masks.pupil_layer(texture, pmask),
        eyeball=masks.eyeball_layer(texture, pmask),
        pupil_mask=pmask,
        hole_mask=hole,
        uvset=uvset,
        meta=meta,
        wrinkles=wr,
        backdrop=make_backdrop(photo, placement, mesh, uvset.uv, float(uvset.ipd_uv[0]), fill),
        mouth_open=None if mouth_open is None else placement.warp(mouth_open.convert("RGB"), fill),
    )
