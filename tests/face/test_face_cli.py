"""The face engine's commands as a user runs them: `mien face stats`, `mien fit`,
`mien render` (and --sheet), with clear errors for bad input and no partial bundle left."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from png_samples import decompression_bomb
from portraits import ASTRONAUT, ASTRONAUT_NOSE, ASTRONAUT_PUPILS

from mien_face.bundle import Bundle

PUPILS = ",".join(f"{v:g}" for v in ASTRONAUT_PUPILS)
NOSE = ",".join(f"{v:g}" for v in ASTRONAUT_NOSE)


def mien(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mien_cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_face_stats_prints_the_mesh_facts() -> None:
    out = mien("face", "stats")
    assert out.returncode == 0, out.stderr
    stats = json.loads(out.stdout)
    assert stats["vertices"] == 138 and stats["triangles"] == 238
    assert stats["control_points"] == 18
    assert stats["strips"] == ["forehead", "brows", "eyes", "nose_cheeks", "mouth", "chin"]
    assert {"brow_inner_L", "upper_lid_R", "mouth_corner_L", "upper_lip", "cheek_R"} <= set(
        stats["feature_groups"]
    )


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("b") / "astronaut"
    r = mien("fit", ASTRONAUT, "--pupils", PUPILS, "--nose", NOSE, "--out", out)
    assert r.returncode == 0, r.stderr
    return out


def test_fit_writes_a_complete_bundle(bundle_dir: Path) -> None:
    names = {p.name for p in bundle_dir.iterdir()}
    assert names == {
        "texture.png",
        "closed.png",
        "pupil.png",
        "eyeball.png",
        "pupil_mask.png",
        "hole_mask.png",
        "wrinkles.png",  # synthesised skin folds (mien_face.wrinkles)
        "backdrop.png",  # the photo around the face (mien_face.backdrop)
        "uvset.json",
        "avatar.json",
    }
    b = Bundle.read(bundle_dir)
    assert b.texture.size == b.hole_mask.size == b.pupil_mask.size == (512, 640)
    meta = json.loads((bundle_dir / "avatar.json").read_text())
    assert meta["source"]["eyes_closed"] == "synthesised"
    assert set(meta["files"]) == names - {"avatar.json"}


def test_render_writes_the_requested_state(bundle_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "happy.png"
    r = mien(
        "render",
        bundle_dir,
        "--expression",
        "happy=0.8",
        "--expression",
        "surprise=0.2",
        "--eyes",
        "0,1",
        "--gaze",
        "-1,0.5",
        "--head",
        "-20,5,0",
        "--size",
        "200",
        "--out",
        out,
    )
    assert r.returncode == 0, r.stderr
    im = Image.open(out)
    assert im.size == (200, 200) and im.mode == "RGBA"
    neutral = tmp_path / "n.png"
    assert mien("render", bundle_dir, "--size", "200", "--out", neutral).returncode == 0
    assert np.abs(np.asarray(im, float) - np.asarray(Image.open(neutral), float)).mean() > 2


def test_render_sheet(bundle_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sheet.png"
    r = mien("render", bundle_dir, "--sheet", "--out", out)
    assert r.returncode == 0, r.stderr
    w, h = Image.open(out).size
    assert w == 7 * 256 and h == 2 * (256 + 26)


def png_bytes(size: tuple[int, int], colour: int = 128) -> bytes:
    buf = io.BytesIO()
    Image.new("L", size, colour).save(buf, format="PNG")
    return buf.getvalue()


@pytest.mark.parametrize(
    ("setup", "args", "message"),
    [
        (
            lambda d: (d / "x.png").write_text("hello"),
            ["x.png", "--pupils", PUPILS],
            "is not a PNG or JPEG image",
        ),
        (
            lambda d: (d / "x.png").write_bytes(decompression_bomb()),
            ["x.png", "--pupils", "1,1,50,1"],
            "decompression bomb refused",
        ),
        (
            lambda d: (d / "x.gif").write_bytes(b"GIF89a" + bytes(20)),
            ["x.gif", "--pupils", PUPILS],
            "is not a PNG or JPEG image",
        ),
        (None, [str(ASTRONAUT), "--pupils", "600,100,700,100"], "outside the 512×512 photo"),
        (None, [str(ASTRONAUT), "--pupils", "200,100,205,100"], "px apart"),
        (None, [str(ASTRONAUT), "--pupils", "200,100"], "--pupils must be 4"),
        (
            lambda d: (d / "m.png").write_bytes(png_bytes((100, 100))),
            [str(ASTRONAUT), "--pupils", PUPILS, "--hole-mask", "m.png"],
            "hole mask is 100×100 but the photo is 512×512",
        ),
        (
            lambda d: (d / "m.png").write_bytes(png_bytes((300, 512))),
            [str(ASTRONAUT), "--pupils", PUPILS, "--pupil-mask", "m.png"],
            "pupil mask is 300×512",
        ),
        (
            lambda d: (d / "c.png").write_bytes(png_bytes((512, 511))),
            [str(ASTRONAUT), "--pupils", PUPILS, "--eyes-closed", "c.png"],
            "eyes-closed photo is",
        ),
        (
            lambda d: (d / "o.png").write_bytes(png_bytes((256, 256))),
            [str(ASTRONAUT), "--pupils", PUPILS, "--mouth-open", "o.png"],
            "mouth-open photo is 256×256 but the photo is 512×512",
        ),
        (None, [str(ASTRONAUT), "--pupils", PUPILS, "--scale-by", "nose"], "needs --nose"),
    ],
)
def test_bad_fit_input_is_named_and_leaves_no_bundle(
    tmp_path: Path, setup: object, args: list[str], message: str
) -> None:
    if callable(setup):
        setup(tmp_path)
    args = [str(tmp_path / a) if a.endswith((".png", ".gif")) and "/" not in a else a for a in args]
    out = tmp_path / "bundle"
    r = mien("fit", *args, "--out", out)
    assert r.returncode == 2, r.stdout + r.stderr
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists(), "no partial bundle"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".mien-")]


def test_fit_refuses_to_overwrite_without_force(bundle_dir: Path) -> None:
    r = mien("fit", ASTRONAUT, "--pupils", PUPILS, "--out", bundle_dir)
    assert r.returncode == 2 and "not empty (use --force" in r.stderr
    before = (bundle_dir / "uvset.json").read_bytes()
    r = mien("fit", ASTRONAUT, "--pupils", PUPILS, "--force", "--out", bundle_dir)
    assert r.returncode == 0, r.stderr
    assert (bundle_dir / "uvset.json").read_bytes() != before, "replaced (no nose this time)"


@pytest.mark.parametrize(
    ("edit", "args", "message"),
    [
        (None, ["--expression", "joy"], "unknown expression 'joy'"),
        (None, ["--expression", "happy=2"], "within 0..1"),
        (None, ["--gaze", "3,0"], "--gaze values must lie within -1..1"),
        (None, ["--out-of-range"], "unrecognized arguments"),
        (lambda uv: uv["uv"].__setitem__(4, [float("nan"), 0.2]), [], "NaN is not a JSON value"),
        (lambda uv: uv["uv"].pop(), [], "137 coordinates; the mesh has 138 vertices"),
    ],
)
def test_bad_render_input_is_named(
    bundle_dir: Path, tmp_path: Path, edit: object, args: list[str], message: str
) -> None:
    src = bundle_dir
    if callable(edit):
        src = tmp_path / "copy"
        src.mkdir()
        for p in bundle_dir.iterdir():
            (src / p.name).write_bytes(p.read_bytes())
        uv = json.loads((src / "uvset.json").read_text())
        edit(uv)
        (src / "uvset.json").write_text(json.dumps(uv))
    out = tmp_path / "o.png"
    r = mien("render", src, *args, "--out", out)
    assert r.returncode == 2, r.stdout + r.stderr
    assert message in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_render_of_a_missing_bundle(tmp_path: Path) -> None:
    r = mien("render", tmp_path / "nothing", "--out", tmp_path / "o.png")
    assert r.returncode == 2 and "is not an avatar bundle" in r.stderr


def test_render_shows_the_person_unless_cut_out_and_opens_the_mouth(
    bundle_dir: Path, tmp_path: Path
) -> None:
    """By default the face is drawn in front of the photo's surroundings (no transparent
    pixel); --cutout draws the face alone; --mouth opens the mouth; a bad --mouth is named."""
    person, cut, mouth = tmp_path / "p.png", tmp_path / "c.png", tmp_path / "m.png"
    assert mien("render", bundle_dir, "--size", "128", "--out", person).returncode == 0
    r = mien("render", bundle_dir, "--size", "128", "--cutout", "--out", cut)
    assert r.returncode == 0, r.stderr
    assert (np.asarray(Image.open(person))[..., 3] == 255).all()
    assert np.asarray(Image.open(cut))[0, 0, 3] == 0
    r = mien("render", bundle_dir, "--size", "128", "--mouth", "1", "--out", mouth)
    assert r.returncode == 0, r.stderr
    diff = np.abs(np.asarray(Image.open(mouth), float) - np.asarray(Image.open(person), float))
    assert diff[64:, :].mean() > 5 * diff[:48, :].mean() + 0.5, "the mouth, not the brows"
    r = mien("render", bundle_dir, "--mouth", "2", "--out", tmp_path / "x.png")
    assert r.returncode == 2 and "--mouth" in r.stderr
