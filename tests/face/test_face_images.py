"""Reading untrusted images: formats, pixel cap before decoding, truncated files, masks."""

from __future__ import annotations

import io

import pytest
from PIL import Image

from mien_face.errors import ImageError
from mien_face.images import load_image


def encoded(im: Image.Image, fmt: str = "PNG") -> bytes:
    buf = io.BytesIO()
    im.save(buf, format=fmt)
    return buf.getvalue()


def test_png_and_jpeg_load() -> None:
    for fmt in ("PNG", "JPEG"):
        im = load_image(encoded(Image.new("RGB", (40, 30), (10, 200, 30)), fmt))
        assert im.size == (40, 30) and im.mode == "RGB"


def test_other_formats_are_refused() -> None:
    for fmt in ("BMP", "GIF", "TIFF"):
        with pytest.raises(ImageError, match="is not a PNG or JPEG image") as e:
            load_image(encoded(Image.new("RGB", (8, 8)), fmt))
        assert e.value.code == "not_an_image"


def test_pixel_cap_is_checked_before_decoding() -> None:
    data = encoded(Image.new("1", (5000, 4000)))
    with pytest.raises(ImageError, match=r"5000×4000 = 20000000 pixels; at most 16777216") as e:
        load_image(data)
    assert e.value.code == "too_many_pixels"
    assert load_image(data, max_pixels=20_000_000).size == (5000, 4000)


def test_truncated_file_is_named() -> None:
    data = encoded(Image.effect_noise((64, 64), 50).convert("RGB"))
    with pytest.raises(ImageError, match="mask .* truncated or corrupt") as e:
        load_image(data[: len(data) // 2], what="mask")
    assert e.value.code == "corrupt_image"


def test_mask_painted_on_transparency_uses_alpha() -> None:
    im = Image.new("RGBA", (10, 10), (0, 0, 0, 0))
    im.putpixel((3, 3), (255, 0, 0, 255))
    mask = load_image(encoded(im), mode="L")
    assert mask.getpixel((3, 3)) == 255 and mask.getpixel((0, 0)) == 0
    opaque = Image.new("RGBA", (10, 10), (255, 255, 255, 255))
    assert load_image(encoded(opaque), mode="L").getpixel((0, 0)) == 255
