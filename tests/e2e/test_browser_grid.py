"""The room page's instanced grid (client_web/gl/grid.js, the room's default drawing
path): a watcher's tiles of two bot-driven avatars, settled, are the Python renderer's
pictures of the states the page received (MAE <= 2/255 per channel): with the backdrop
(the room's default view), cut out, and without masks at a large tile (full-size
textures), and with the backdrop at a small one (textures shrunk to the tile: what a big
room shows). A settled room draws no tile again (frames go on, nothing is re-rasterised)
until a face moves, and then only that face's tile."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from browser_helpers import (
    Bot,
    ServerProcess,
    create_room,
    decode_pixels,
    errors_in,
    open_room_page,
    room_link,
    upload_bundle,
    wait_members,
)

from mien_face import animation
from mien_face.bundle import Bundle, make_bundle
from mien_face.demo import PORTRAITS, portrait_path
from mien_face.expressions import default_library
from mien_face.images import load_image
from mien_face.render.context import create_context
from mien_face.render.renderer import FaceRenderer
from mien_face.synthetic import make_face

pytestmark = [pytest.mark.browser, pytest.mark.gl, pytest.mark.slow]

TOLERANCE = 2.0
LIB = default_library()
STATES = {
    "a": {"expressions": {LIB.id_of("happy"): 1.0}, "gaze": (0.5, 0.25), "head": (15.0, -6.0, 4.0)},
    "b": {
        "expressions": {LIB.id_of("surprise"): 0.8},
        "eyes": (0.6, 0.6),
        "head": (-10.0, 5.0, 0.0),
    },
}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    srv = ServerProcess(tmp_path_factory.mktemp("server"))
    try:
        srv.start(timeout_s=90)  # a loaded machine (the suite beside other work) starts slowly
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def room(server: Any, browser: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    root = tmp_path_factory.mktemp("bundles")
    _, _, pupils_px, nose_px = PORTRAITS["astronaut"]
    photo = load_image(portrait_path("astronaut"))
    make_bundle(photo, pupils_px, nose=nose_px, name="astronaut").write(root / "a")
    im, pupils, nose = make_face(3)
    closed, _, _ = make_face(3, closed=True)
    make_bundle(im, pupils, nose=nose, eyes_closed=closed, name="synthetic-3").write(root / "b")
    faces = {k: upload_bundle(server.url, root / k) for k in ("a", "b")}
    made = create_room(server.url, "grid")
    bots = {k: Bot(server.url, made, faces[k]) for k in faces}
    for k, bot in bots.items():
        bot.set(**STATES[k])
    pages: list[Any] = []
    try:
        yield server, browser, made, faces, bots, pages
    finally:
        for p in pages:
            p.context.close()
        for bot in bots.values():
            bot.close()


def _settle(page: Any) -> None:
    """Until the page has drawn no tile for 10 frames in a row (the faces arrived at
    their targets and stay as drawn)."""
    page.wait_for_function(
        """() => { const s = mienTest.view().stage; window.__quiet ??= [0, s.frames];
        const [n, f] = window.__quiet;
        if (s.frames !== f) window.__quiet = [s.lastDrawn === 0 ? n + 1 : 0, s.frames];
        return window.__quiet[0] >= 10; }""",
        timeout=30_000,
        polling=20,
    )
    page.evaluate("delete window.__quiet")


def _python(
    server: Any, face: dict[str, Any], fields: dict[str, Any], size: int, tmp: Path, **opts: bool
) -> Any:
    d = tmp / face["id"]
    if not d.exists():
        d.mkdir()
        for name, url in face["assets"].items():
            (d / name).write_bytes(httpx.get(server.url + url).raise_for_status().content)
    r = FaceRenderer(create_context(), size)
    try:
        gpu = r.upload(Bundle.read(d))
        names = {i: n for i, n in enumerate(r.lib.names)}
        row = animation.state(
            r.lib,
            expressions={names[int(i)]: float(w) for i, w in fields["expressions"]},
            eyes=tuple(fields["eyes"]),
            gaze=tuple(fields["gaze"]),
            head=tuple(fields["head"]),
            wrinkle=float(fields["wrinkle"]),
            mouth=float(fields.get("mouth") or 0.0),
        )
        return np.asarray(r.render_state(gpu, row, **{"backdrop": True, **opts}))
    finally:
        r.release()


def _compare(
    page: Any, server: Any, faces: dict[str, Any], tmp: Path, **opts: bool
) -> dict[str, float]:
    for k, v in opts.items():
        page.evaluate(f"mienTest.view().stage.{k} = {str(v).lower()}")
    _settle(page)
    size = int(page.evaluate("mienTest.tileSize()"))
    out = {}
    for m in page.evaluate("mienTest.members()"):
        face = next(f for f in faces.values() if f["id"] == m["avatarId"])
        js = decode_pixels(page.evaluate(f"mienTest.tilePixels({m['slot']})"), size)
        py = _python(server, face, m["fields"], size, tmp, **opts)
        mae = np.abs(js.astype(float) - py.astype(float)).mean(axis=(0, 1))
        out[face["name"]] = float(mae.max())
        if opts.get("backdrop", True):
            assert js[..., 3].min() == 255, "the backdrop leaves holes in the tile"
    return out


def test_grid_tiles_match_python_and_rest_when_settled(room: Any, tmp_path: Path) -> None:
    server, browser, made, faces, bots, pages = room
    page = open_room_page(browser, room_link(server.url, made))
    pages.append(page)
    wait_members(page, 2, timeout_s=90)
    assert page.evaluate("mienTest.view().stage.path") == "grid"
    big = _compare(page, server, faces, tmp_path)
    cutout = _compare(page, server, faces, tmp_path, backdrop=False)
    nomask = _compare(page, server, faces, tmp_path, masking=False, backdrop=True)
    big_size = page.evaluate("mienTest.tileSize()")
    factor_big = page.evaluate("mienTest.view().stage.renderer.factor")
    # zoomed out to 50 %: small tiles (in device pixels), textures shrunk
    link = room_link(server.url, made)
    small_page = open_room_page(browser, link, viewport=(900, 600), scale=0.5, ready_ms=60_000)
    pages.append(small_page)
    wait_members(small_page, 2, timeout_s=90)
    small = _compare(small_page, server, faces, tmp_path)
    small_size = small_page.evaluate("mienTest.tileSize()")
    factor_small = small_page.evaluate("mienTest.view().stage.renderer.factor")
    print(
        f"\ngrid tile vs Python render, MAE (max channel, 1/255): {big_size}px tiles "
        f"(textures /{factor_big}) {big}, cut out {cutout}, no masks {nomask}; "
        f"{small_size}px tiles (textures /{factor_small}) {small}"
    )
    assert factor_big == 1 and factor_small >= 2
    for maes in (big, cutout, nomask, small):
        assert max(maes.values()) <= TOLERANCE, (big, cutout, nomask, small)
    # settled: frames go on, nothing is drawn again; a change draws only the face that moved
    page = small_page
    page.evaluate("""() => { window.__drawn = new Set(); const s = mienTest.view().stage;
        window.__f0 = s.frames; const prev = s.onFrame;
        s.onFrame = (ts, d) => { d.forEach((x) => window.__drawn.add(x)); prev?.(ts, d); }; }""")
    page.wait_for_function("mienTest.view().stage.frames > window.__f0 + 5", timeout=20_000)
    assert page.evaluate("[...window.__drawn]") == [], "a settled tile was drawn again"
    bots["a"].set(expressions={LIB.id_of("anger"): 1.0})
    page.wait_for_function("window.__drawn.size > 0", timeout=20_000)
    f1 = page.evaluate("mienTest.view().stage.frames")
    page.wait_for_function(f"mienTest.view().stage.frames > {f1} + 5", timeout=20_000)
    assert page.evaluate("[...window.__drawn]") == [bots["a"].slot]
    assert not errors_in(page), page.mien_logs
