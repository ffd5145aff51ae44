"""Where the studio's photo comes from, and what a person sees when it is wrong, in
Chromium on a real server: the camera (Chromium's fake device playing a Y4M made here
from a sample portrait: countdown, photo, markers, retake, a face in the room); a marker
dragged onto an ear refused beside the photo; a file that is not an image, one that does
not decode and one over the server's size limit each refused beside the file input, in
the viewport, until dismissed; a marker dragged a little is a correction the fit follows."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from browser_helpers import (
    CHROMIUM,
    CHROMIUM_ARGS,
    create_room,
    errors_in,
    need,
    open_room_page,
    playwright_or_skip,
    room_link,
    wait_members,
)
from PIL import Image

from mien_face.demo import portrait_path

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def write_y4m(photo: Path, out: Path, size: tuple[int, int] = (640, 480)) -> Path:
    """``photo`` framed in a ``size`` picture, as one I420 frame of a YUV4MPEG2 file."""
    w, h = size
    im = Image.open(photo).convert("RGB")
    im.thumbnail((h, h))
    frame = Image.new("RGB", size, (120, 120, 120))
    frame.paste(im, ((w - im.width) // 2, (h - im.height) // 2))
    ycc = np.asarray(frame.convert("YCbCr"), dtype=np.float64)
    y = ycc[..., 0].astype(np.uint8)
    # 4:2:0: each chroma sample the mean of a 2 x 2 block
    cb = ycc[..., 1].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3)).round().astype(np.uint8)
    cr = ycc[..., 2].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3)).round().astype(np.uint8)
    header = f"YUV4MPEG2 W{w} H{h} F30:1 Ip A1:1 C420jpeg\n".encode()
    out.write_bytes(header + b"FRAME\n" + y.tobytes() + cb.tobytes() + cr.tobytes())
    return out


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """Chromium with a fake camera (one Playwright per module: this replaces conftest's)."""
    y4m = write_y4m(portrait_path("astronaut"), tmp_path_factory.mktemp("cam") / "face.y4m")
    sync_playwright = playwright_or_skip()
    need(Path(CHROMIUM).exists(), f"{CHROMIUM} is missing")
    with sync_playwright() as p:
        br = p.chromium.launch(
            executable_path=CHROMIUM,
            args=[
                *CHROMIUM_ARGS,
                "--use-fake-device-for-media-stream",
                "--use-fake-ui-for-media-stream",
                f"--use-file-for-fake-video-capture={y4m}",
            ],
        )
        yield br
        br.close()


BOXES = """([m, a]) => [m, a].map((e) => {
    const r = e.getBoundingClientRect();
    return {x: r.x, y: r.y, width: r.width, height: r.height};
})"""


def in_view_below(page: Any, msg: Any, anchor: Any) -> None:
    """``msg`` is visible, wholly inside the viewport and just below ``anchor``. Both boxes
    are read in one step, once the layout has stopped moving (the page may still be
    hiding the previous photo: read one at a time, the two boxes came from two layouts)."""
    msg.wait_for(state="visible", timeout=30_000)
    msg.scroll_into_view_if_needed()
    handles = [msg.element_handle(), anchor.element_handle()]
    box, a = settled(page, lambda: page.evaluate(BOXES, handles))
    view = page.viewport_size
    # (scrolled into view at the page's bottom edge, its box may end a fraction past it)
    assert box["y"] >= 0 and box["y"] + box["height"] <= view["height"] + 1, (box, view)
    assert box["x"] >= 0 and box["x"] + box["width"] <= view["width"] + 1, (box, view)
    assert 0 <= box["y"] - (a["y"] + a["height"]) < 40, (box, a)


def settled(page: Any, read: Callable[[], Any]) -> Any:
    """What ``read()`` gives once it gave the same four times 50 ms apart (at most 5 s):
    the page's layout has stopped moving."""
    last, still = None, 0
    for _ in range(100):
        now = read()
        still = still + 1 if now == last else 0
        if still >= 3:
            break
        last = now
        page.wait_for_timeout(50)
    return now


def drag_on_photo(page: Any, points: list[tuple[float, float]]) -> None:
    """Press at ``points[0]`` (photo pixels) on the picker's photo, move through the rest and
    release. The canvas's box is read once it has stopped moving (the page's late layout,
    a panel above it filling in, shifted it between the read and the press, and the press
    took a neighbouring marker) and again before each step."""
    canvas = page.locator("canvas.photo")
    canvas.scroll_into_view_if_needed()
    page.wait_for_load_state("networkidle")
    settled(page, canvas.bounding_box)
    width = page.evaluate("document.querySelector('canvas.photo').width")

    def at(p: tuple[float, float]) -> tuple[float, float]:
        b = canvas.bounding_box()
        s = b["width"] / width
        return b["x"] + p[0] * s, b["y"] + p[1] * s

    page.mouse.move(*at(points[0]))
    page.mouse.down()
    for p in points[1:]:
        page.mouse.move(*at(p), steps=3)
    page.mouse.up()


def photo_rgba(page: Any) -> np.ndarray:
    """The picker canvas's own pixels, (h, w, 4)."""
    w, h, data = page.evaluate(
        """() => { const c = document.querySelector('canvas.photo');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        return [c.width, c.height, Array.from(d)]; }"""
    )
    return np.asarray(data, dtype=np.uint8).reshape(h, w, 4)


def test_camera_countdown_photo_markers_and_retake(server: Any, browser: Any) -> None:
    link = room_link(server.url, create_room(server.url, "camera"))
    page = open_room_page(browser, link, viewport=(1100, 900))
    page.click("#camera-open")
    page.locator("video.camera-live").wait_for(state="visible")
    page.wait_for_function("document.querySelector('video.camera-live').videoWidth === 640")
    page.click("#camera-shoot")
    assert page.inner_text(".camera-count") == "3"
    page.locator("canvas.photo").wait_for(state="visible", timeout=10_000)
    assert page.locator("video.camera-live").is_hidden(), "the camera is off once a photo is kept"
    assert page.evaluate("document.querySelector('canvas.photo').width") == 640
    page.wait_for_function(
        "document.querySelector('.picker .hint').textContent.includes('drag a marker')",
        timeout=30_000,
    )
    page.click("#camera-retake")
    page.locator("video.camera-live").wait_for(state="visible")
    page.click("#camera-shoot")
    page.wait_for_function(
        "document.querySelector('.picker .hint').textContent.includes('drag a marker')",
        timeout=30_000,
    )
    page.fill("#face-name", "Cam")
    page.click("#make-face")
    members = wait_members(page, 1, timeout_s=60)
    assert members[0]["name"] == "Cam"
    assert not errors_in(page), page.mien_logs
    page.context.close()


def test_marker_on_the_ear_is_refused_beside_the_photo(server: Any, browser: Any) -> None:
    photo = portrait_path("astronaut")
    found = httpx.post(
        f"{server.url}/api/landmarks", files={"photo": ("a.png", photo.read_bytes())}, timeout=60
    ).json()
    page = open_room_page(browser, room_link(server.url, create_room(server.url, "ear")))
    page.set_input_files("#photo-input", str(photo))
    canvas = page.locator("canvas.photo")
    page.wait_for_function(
        "document.querySelector('.picker .hint').textContent.includes('drag a marker')",
        timeout=30_000,
    )
    x, y = found["points"]["pupil_L"]
    # the face's outer edge on the image's right, at the eye's height, just inside the outline
    # (so the marker is on the face, but where an ear would be)
    ipd = abs(found["points"]["pupil_R"][0] - found["points"]["pupil_L"][0])
    ear_x = max(px for px, py in found["outline"] if abs(py - y) < 0.3 * ipd) - 4
    drag_on_photo(page, [(x, y), ((x + ear_x) / 2, y), (ear_x, y)])
    page.wait_for_function(
        "document.querySelector('canvas.photo + .field-error')?.textContent.includes('an ear')",
        timeout=30_000,
    )
    msg = page.locator("canvas.photo + .field-error")
    in_view_below(page, msg, canvas)
    assert "side of the head" in msg.inner_text()
    before = len(httpx.get(f"{server.url}/api/avatars").json()["avatars"])
    page.fill("#face-name", "Ear")
    page.click("#make-face")
    in_view_below(page, page.locator("canvas.photo + .field-error"), canvas)
    page.wait_for_timeout(500)
    assert len(httpx.get(f"{server.url}/api/avatars").json()["avatars"]) == before, "not sent"
    page.context.close()


def noise_png(nbytes: int) -> bytes:
    side = int((nbytes / 3) ** 0.5) + 64
    rng = np.random.default_rng(1)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, (side, side, 3), dtype=np.uint8)).save(buf, "PNG")
    return buf.getvalue()


@pytest.mark.parametrize(
    ("name", "mime", "words"),
    [
        ("notes.txt", "text/plain", '"notes.txt" is not an image the server reads (text/plain)'),
        ("broken.png", "image/png", '"broken.png" is not an image (it cannot be decoded)'),
        ("huge.png", "image/png", "the server takes photos up to 8.0 MB"),
    ],
)
def test_bad_files_are_refused_beside_the_file_input(
    server: Any, browser: Any, name: str, mime: str, words: str
) -> None:
    data = {"notes.txt": b"hello", "broken.png": b"\x89PNG\r\n\x1a\nnot really"}.get(name)
    if data is None:
        data = noise_png(8 * 1024 * 1024 + 4096)
        assert len(data) > 8 * 1024 * 1024
    page = open_room_page(browser, room_link(server.url, create_room(server.url, "bad")))
    page.set_input_files("#photo-input", str(portrait_path("hopper")))
    page.locator("canvas.photo").wait_for(state="visible")
    page.set_input_files("#photo-input", {"name": name, "mimeType": mime, "buffer": data})
    label = page.locator("label.photo-source")
    msg = page.locator("label.photo-source + .field-error")
    in_view_below(page, msg, label)
    assert words in msg.inner_text()
    assert page.locator("canvas.photo").is_hidden(), "the previous photo is not kept"
    assert not page.locator("#make-face").is_enabled()
    page.wait_for_timeout(4500)
    assert msg.is_visible(), "stays"
    msg.locator(".dismiss").click()
    assert msg.count() == 0
    page.context.close()


def test_a_dragged_marker_moves_the_fit(server: Any, browser: Any) -> None:
    from mien_face.mesh import default_mesh

    photo = portrait_path("astronaut")
    auto = httpx.post(
        f"{server.url}/api/landmarks",
        params={"uvset": "true"},
        files={"photo": ("a.png", photo.read_bytes())},
        timeout=60,
    ).json()
    page = open_room_page(browser, room_link(server.url, create_room(server.url, "drag")))
    page.set_input_files("#photo-input", str(photo))
    page.wait_for_function(
        "document.querySelector('.picker .hint').textContent.includes('drag a marker')",
        timeout=30_000,
    )
    x, y = auto["points"]["mouth_corner_L"]
    drag_on_photo(page, [(x, y), (x + 5, y), (x + 10, y)])
    err = page.locator("canvas.photo + .field-error")
    assert err.count() == 0, f"a plausible correction, refused: {err.all_inner_texts()}"
    blue = marker_centres(photo_rgba(page), (80, 200, 255))
    near = np.hypot(blue[:, 0] - (x + 10), blue[:, 1] - y) < 3
    assert near.any(), "the picker shows no marker where the mouth corner was dragged to"
    page.fill("#face-name", "Moved")
    page.click("#make-face")
    (member,) = wait_members(page, 1, timeout_s=60)
    made = httpx.get(f"{server.url}/api/avatars/{member['avatarId']}/uvset").json()
    v = default_mesh().control_points["mouth_corner_L"]
    du = made["uv"][v][0] - auto["uvset"]["uv"][v][0]
    assert du > 0.005, f"the mouth corner's UV moved {du} with its marker"
    page.context.close()


def marker_centres(rgba: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    """(x, y) of each pixel drawn in a marker's ``colour`` (at the picker's 0.9 alpha)."""
    px = rgba[..., :3].astype(float)
    lo = 0.9 * np.asarray(colour) - 1
    hi = 0.9 * np.asarray(colour) + 0.1 * 255 + 1
    ys, xs = np.nonzero(np.all((px >= lo) & (px <= hi), axis=-1))
    return np.stack([xs, ys], axis=1).astype(float)


@pytest.mark.parametrize("name", ["astronaut", "hopper"])
def test_markers_appear_on_the_hand_marked_features(server: Any, browser: Any, name: str) -> None:
    """What the person sees: the pupil and nose markers the picker draws over the photo lie
    within 0.1 IPD (pupils) and 0.15 IPD (nose) of the points marked by hand on the
    portrait (tests/face/portraits.py), read from the canvas's own pixels."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "face"))
    import portraits

    pupils = getattr(portraits, f"{name.upper()}_PUPILS")
    nose = getattr(portraits, f"{name.upper()}_NOSE")
    page = open_room_page(browser, room_link(server.url, create_room(server.url, "marks")))
    page.set_input_files("#photo-input", str(portrait_path(name)))
    page.wait_for_function(
        "document.querySelector('.picker .hint').textContent.includes('drag a marker')",
        timeout=30_000,
    )
    rgba = photo_rgba(page)
    x1, y1, x2, y2 = pupils
    ipd = float(np.hypot(x2 - x1, y2 - y1))
    yellow = marker_centres(rgba, (255, 220, 0))
    assert len(yellow) > 20, "no pupil markers drawn"
    mid = (x1 + x2) / 2
    for hx, hy, side in ((x1, y1, yellow[:, 0] < mid), (x2, y2, yellow[:, 0] >= mid)):
        assert side.sum() > 10, f"no pupil marker on the {'left' if hx < mid else 'right'}"
        cx, cy = np.median(yellow[side], axis=0)
        assert np.hypot(cx - hx, cy - hy) < 0.1 * ipd, ((cx, cy), (hx, hy), ipd)
    red = marker_centres(rgba, (255, 80, 80))
    assert len(red) > 10, "no nose marker drawn"
    cx, cy = np.median(red, axis=0)
    assert np.hypot(cx - nose[0], cy - nose[1]) < 0.15 * ipd, ((cx, cy), nose, ipd)
    page.context.close()
