"""Reading untrusted images: PNG and JPEG only, a pixel cap checked from the header before
anything is decoded, decompression-bomb warnings treated as errors, EXIF orientation
applied. Everything that takes a photo or a mask from a user goes through ``load_image``."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

from PIL import Image, ImageOps, UnidentifiedImageError

from mien_face.errors import ImageError

FORMATS = ("PNG", "JPEG")
MAX_PIXELS = 4096 * 4096


def load_image(
    source: bytes | Path,
    *,
    what: str = "photo",
    mode: str = "RGB",
    max_pixels: int = MAX_PIXELS,
) -> Image.Image:
    """Decode ``source`` (bytes or a file path) into a fully loaded image of ``mode``.

    Raises ImageError with code ``not_an_image``, ``too_many_pixels``,
    ``decompression_bomb`` or ``corrupt_image``, naming ``what`` in the message.
    """
    if isinstance(source, Path):
        try:
            data = source.read_bytes()
        except OSError as e:
            raise ImageError(
                f"{what}: cannot read {source}: {e.strerror}", code="unreadable"
            ) from e
    else:
        data = source
    with warnings.catch_warnings():
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        try:
            im: Image.Image = Image.open(io.BytesIO(data), formats=FORMATS)
        except UnidentifiedImageError:
            raise ImageError(f"{what} is not a PNG or JPEG image", code="not_an_image") from None
        except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
            raise ImageError(
                f"{what} declares too many pixels; decompression bomb refused ({e})",
                code="decompression_bomb",
            ) from None
        except (OSError, SyntaxError, ValueError) as e:
            raise ImageError(f"{what} is not a readable image: {e}", code="corrupt_image") from e
        w, h = im.size
        if w < 1 or h < 1:
            raise ImageError(f"{what} has no pixels", code="corrupt_image")
        if w * h > max_pixels:
            raise ImageError(
                f"{what} is {w}×{h} = {w * h} pixels; at most {max_pixels} are accepted",
                code="too_many_pixels",
            )
        try:
            im.load()
            im = ImageOps.exif_transpose(im) or im
        except (Image.DecompressionBombError, Image.DecompressionBombWarning):
            raise ImageError(
                f"{what} decompresses to too many pixels (decompression bomb refused)",
                code="decompression_bomb",
            ) from None
        except (OSError, SyntaxError, ValueError) as e:
            raise ImageError(f"{what} is truncated or corrupt: {e}", code="corrupt_image") from e
    if mode == "L" and im.mode in ("RGBA", "LA"):
        alpha = im.getchannel("A")
        lo = alpha.getextrema()[0]
        if isinstance(lo, int | float) and lo < 255:
            # A mask painted on a transparent layer: opaque paint marks the region.
            return alpha
    return im.convert(mode)


def encode_png(im: Image.Image) -> bytes:
    """Deterministic PNG bytes (same pixels -> same bytes, so content hashes are stable)."""
    buf = io.BytesIO()
    im.save(buf, format="PNG", compress_level=6, optimize=False)
    return buf.getvalue()
