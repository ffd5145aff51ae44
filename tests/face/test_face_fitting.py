"""Fitting a photo: m = λ/μ, default UVs on the image edge, scaling by interpupillary
distance (or eye-line-to-nose-tip), cropping portraits of any framing to the face, and the
method's adjustment order."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from portraits import ASTRONAUT_NOSE, ASTRONAUT_PUPILS

from mien_face.bundle import make_bundle
from mien_face.errors import FitError, UVSetError
from mien_face.fitting import order_pupils, place
from mien_face.mesh import default_mesh
from mien_face.uvset import UVSet


def test_pixel_to_texture_coordinate_is_pixel_over_size() -> None:
    m = default_mesh()
    w, h = m.texture_size
    uv = UVSet.default(m)
    px = uv.pupils_uv * np.array([w, h])
    np.testing.assert_allclose(px / np.array([w, h]), m.pupil_uv_default)


def test_default_uvs_map_the_image_edge_to_the_mesh_edge() -> None:
    m = default_mesh()
    uv = m.uv_default
    assert uv[:, 0].min() == 0.0 and uv[:, 0].max() == 1.0
    assert uv[:, 1].min() == 0.0 and uv[:, 1].max() == 1.0
    top = int(np.argmax(m.vertices[:, 1]))
    assert uv[top, 1] == 0.0, "v runs down from the top edge"


def test_pupils_land_on_the_reference_pupils_whatever_the_scale() -> None:
    m = default_mesh()
    w, h = m.texture_size
    for pupils in ([100, 200, 180, 210], [1500, 900, 1200, 880]):
        p = order_pupils(pupils, (2000, 2000))
        t = place(p, m).to_texture(p) / np.array([w, h])
        np.testing.assert_allclose(t, m.pupil_uv_default, atol=1e-9)


def test_scale_is_the_ratio_of_interpupillary_distances() -> None:
    m = default_mesh()
    ref_ipd = m.texture_size[0] / (m.bbox[2] - m.bbox[0])
    p = order_pupils([100, 100, 150, 100], (400, 400))
    assert place(p, m).scale == pytest.approx(ref_ipd / 50)


def test_scale_by_eye_line_to_nose_tip() -> None:
    m = default_mesh()
    p = order_pupils([100, 100, 150, 100], (400, 400))
    nose = np.array([125.0, 140.0])
    pl = place(p, m, nose_px=nose, scale_by="nose")
    ref = -m.vertices[m.nose_tip, 1] * m.texture_size[0] / (m.bbox[2] - m.bbox[0])
    assert pl.scale == pytest.approx(ref / 40)
    t = pl.to_texture(np.array([125.0, 100.0]))  # eye midpoint stays on the reference
    mid = m.pupil_uv_default.mean(axis=0) * np.array(m.texture_size)
    np.testing.assert_allclose(t, mid, atol=1e-9)
    with pytest.raises(FitError, match="needs the nose"):
        place(p, m, scale_by="nose")


def test_pupils_either_order_give_the_same_bundle(astronaut_photo: Image.Image) -> None:
    x1, y1, x2, y2 = ASTRONAUT_PUPILS
    a = make_bundle(astronaut_photo, (x1, y1, x2, y2))
    b = make_bundle(astronaut_photo, (x2, y2, x1, y1))
    assert a.texture.tobytes() == b.texture.tobytes()
    assert a.uvset.pupils_uv.tolist() == b.uvset.pupils_uv.tolist()


def test_a_full_length_portrait_still_gives_a_face_filling_texture(
    astronaut_photo: Image.Image,
) -> None:
    """The face is cropped out of a large canvas where it is small and off-centre."""
    canvas = Image.new("RGB", (1800, 2600), (90, 110, 130))
    small = astronaut_photo.resize((256, 256), Image.Resampling.LANCZOS)
    canvas.paste(small, (1100, 300))
    k = 0.5
    pupils = [1100 + k * v if i % 2 == 0 else 300 + k * v for i, v in enumerate(ASTRONAUT_PUPILS)]
    nose = (1100 + k * ASTRONAUT_NOSE[0], 300 + k * ASTRONAUT_NOSE[1])
    wide = make_bundle(canvas, pupils, nose=nose)
    direct = make_bundle(
        small,
        [k * v for v in ASTRONAUT_PUPILS],
        nose=(k * ASTRONAUT_NOSE[0], k * ASTRONAUT_NOSE[1]),
    )
    assert wide.texture.size == default_mesh().texture_size
    a = np.asarray(wide.texture.convert("RGB"), dtype=float)
    b = np.asarray(direct.texture.convert("RGB"), dtype=float)
    # Same face, same place; only the fill beyond the small photo's edge differs.
    centre = (slice(150, 500), slice(100, 412))
    assert np.abs(a[centre] - b[centre]).mean() < 2.0


def test_adjustments_run_in_the_methods_order(astronaut_photo: Image.Image) -> None:
    m = default_mesh()
    b = make_bundle(astronaut_photo, ASTRONAUT_PUPILS, nose=ASTRONAUT_NOSE)
    ops = [s["op"] for s in b.uvset.steps]
    assert ops[0] == "shift_all"
    assert ops[1:4] == ["shift_strip"] * 3
    assert ops[4] == "nudge"
    assert ops[5:] in ([], ["clamp"])
    # The nose vertex now samples the photo's nose tip.
    nose_tex = b.meta["source"]["nose_px"]
    assert nose_tex == list(ASTRONAUT_NOSE)
    # The eyes stayed on the pupils: eye-corner row unchanged from the defaults.
    eyes = m.strips["eyes"]
    np.testing.assert_allclose(b.uvset.uv[eyes], m.uv_default[eyes], atol=1e-9)


def test_strip_shift_moves_only_that_strip() -> None:
    m = default_mesh()
    uv = UVSet.default(m).shift_strip("mouth", [0.02, 0.0], m)
    moved = np.flatnonzero(np.abs(uv.uv - m.uv_default).sum(axis=1) > 0)
    assert set(moved.tolist()) == set(m.strips["mouth"].tolist())
    np.testing.assert_allclose(
        uv.uv[m.strips["mouth"], 0] - m.uv_default[m.strips["mouth"], 0], 0.02
    )
    with pytest.raises(UVSetError, match="unknown strip 'hair'"):
        UVSet.default(m).shift_strip("hair", [0.01, 0.0], m)


@pytest.mark.parametrize(
    ("pupils", "message"),
    [
        ((10, 10, 900, 10), "outside the 512×512 photo"),
        ((100, 100, 105, 100), "px apart"),
        ((100, 100, 120, 200), "tilted"),
    ],
)
def test_implausible_pupils_are_refused(
    astronaut_photo: Image.Image, pupils: tuple[float, ...], message: str
) -> None:
    with pytest.raises(FitError, match=message):
        make_bundle(astronaut_photo, pupils)


def test_nose_far_from_the_face_is_refused(astronaut_photo: Image.Image) -> None:
    with pytest.raises(FitError, match="nose"):
        make_bundle(astronaut_photo, ASTRONAUT_PUPILS, nose=(224.0, 300.0))
