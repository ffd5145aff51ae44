"""The face-engine work behind the avatar routes (no routes here): turn a bundle fitted
by ``mien_face.fit`` into what the store takes, validate an uploaded bundle, rebuild the
layers an image replacement touches. Plain synchronous functions over bytes, run by the
routes in worker threads; every refusal is a ``FaceError`` or ``Unprocessable`` naming
the problem, raised before anything is stored."""

from __future__ import annotations

import io
import json
import math
import warnings
from dataclasses import dataclass
from typing import Any

from PIL import Image

from mien_face import masks
from mien_face.bundle import IMAGE_FILES, OPTIONAL_FILES, Bundle
from mien_face.errors import ImageError
from mien_face.images import FORMATS, encode_png, load_image
from mien_face.uvset import UVSet
from mien_protocol import safejson
from mien_server.errors import Unprocessable

BUNDLE_FILES = (*IMAGE_FILES, *OPTIONAL_FILES, "uvset.json", "avatar.json")

# PUT /api/avatars/{id}/images/{name}: name -> (bundle file, decode mode)
REPLACEABLE = {
    "closed": ("closed.png", "RGB"),
    "pupil_mask": ("pupil_mask.png", "L"),
    "hole_mask": ("hole_mask.png", "L"),
    "wrinkles": ("wrinkles.png", "RGBA"),
}


@dataclass(frozen=True, slots=True)
class Fitted:
    """A validated bundle ready for the store (avatar.json is recomposed there)."""

    files: dict[str, bytes]
    uvset: dict[str, Any]
    meta: dict[str, Any]
    texture_size: tuple[int, int]


def parse_point_list(text: str, n: int, what: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != n or not all(math.isfinite(v) for v in values):
        want = ",".join(f"v{k + 1}" for k in range(n))
        raise Unprocessable(
            f"{what} must be {n} comma-separated numbers ({want}), not {text[:80]!r}",
            code=f"bad_{what}",
        )
    return values


def fitted(bundle: Bundle) -> Fitted:
    """A bundle as the store takes it (its files encoded, avatar.json split into meta)."""
    files = bundle.files()
    meta = json.loads(files.pop("avatar.json"))
    meta.pop("files", None)
    return Fitted(
        files=files, uvset=bundle.uvset.to_json(), meta=meta, texture_size=bundle.texture.size
    )


def _check_pixels(data: bytes, what: str, max_pixels: int) -> None:
    """Refuse an image over the pixel cap from its header alone (Bundle.from_files then
    decodes it with the engine's own bomb protection)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        try:
            with Image.open(io.BytesIO(data), formats=FORMATS) as im:
                w, h = im.size
        except (Image.DecompressionBombError, Image.DecompressionBombWarning):
            raise ImageError(
                f"{what} declares too many pixels (decompression bomb refused)",
                code="decompression_bomb",
            ) from None
        except Exception:
            return
    if w * h > max_pixels:
        raise ImageError(
            f"{what} is {w}×{h} = {w * h} pixels; at most {max_pixels} are accepted",
            code="too_many_pixels",
        )


def load_bundle(files: dict[str, bytes], *, name: str | None, max_pixels: int) -> Fitted:
    """Files as ``mien fit`` writes them -> a validated, re-encoded bundle."""
    unknown = sorted(set(files) - set(BUNDLE_FILES))
    if unknown:
        raise Unprocessable(
            f"not bundle files: {', '.join(unknown)} (a bundle holds {', '.join(BUNDLE_FILES)})",
            code="bad_bundle",
        )
    for fname, data in files.items():
        if fname.endswith(".png"):
            _check_pixels(data, fname, max_pixels)
    bundle = Bundle.from_files(files)
    if name is not None:
        bundle.meta["name"] = name
    return fitted(bundle)


def uvset_file(obj: Any) -> tuple[dict[str, Any], bytes]:
    """Validate a UV set; returns (normalised JSON, uvset.json bytes as bundles hold it)."""
    uv = UVSet.from_json(obj).to_json()
    return uv, (safejson.dumps(uv, indent=1) + "\n").encode()


def replace_image(
    kind: str, data: bytes, *, texture_png: bytes, size: tuple[int, int], max_pixels: int
) -> dict[str, bytes]:
    """The bundle files that change when image ``kind`` is replaced: the image itself and
    the layers cut with it (a hole mask re-cuts the face layer, a pupil mask the pupil and
    eyeball layers)."""
    fname, mode = REPLACEABLE[kind]
    im = load_image(data, what=kind.replace("_", " "), mode=mode, max_pixels=max_pixels)
    if im.size != size:
        raise ImageError(
            f"{kind.replace('_', ' ')} is {im.size[0]}×{im.size[1]}; the "
            f"texture is {size[0]}×{size[1]}",
            code="size_mismatch",
        )
    out = {fname: encode_png(im)}
    if kind in ("hole_mask", "pupil_mask"):
        texture = load_image(texture_png, what="texture", mode="RGB", max_pixels=max_pixels)
        if kind == "hole_mask":
            out["texture.png"] = encode_png(masks.face_layer(texture, im))
        else:
            out["pupil.png"] = encode_png(masks.pupil_layer(texture, im))
            out["eyeball.png"] = encode_png(masks.eyeball_layer(texture, im))
    return out
