"""Two browsers in one room through a real server: page A sets "happy" with its button and
page B's canvas shows A's face smiling — B gets the frame within one server tick and
draws it in its next animation frame (the latency is measured and printed) — and the
settled face on B's canvas is the Python renderer's happy face (MAE <= 2/255). A's other
controls reach B as well: blink (key B), wink, eye contact, head drag, weight sliders; and
the bandwidth readout shows what each avatar costs."""

from __future__ import annotations

import random
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from browser_helpers import (
    create_room,
    decode_pixels,
    errors_in,
    open_room_page,
    room_link,
    running_server,
    upload_bundle,
    wait_members,
)

from mien_face import animation
from mien_face.bundle import Bundle, make_bundle
from mien_face.demo import PORTRAITS, portrait_path
from mien_face.images import load_image
from mien_face.render.context import create_context
from mien_face.render.renderer import FaceRenderer
from mien_face.synthetic import make_face

pytestmark = [pytest.mark.browser, pytest.mark.gl, pytest.mark.slow]

TICK_HZ = 30.0
TRIALS = 7


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    with running_server(tmp_path_factory.mktemp("server"), tick_hz=TICK_HZ) as srv:
        yield srv


@pytest.fixture(scope="module")
def faces(server: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    root = tmp_path_factory.mktemp("bundles")
    _, _, pupils_px, nose_px = PORTRAITS["astronaut"]
    photo = load_image(portrait_path("astronaut"))
    make_bundle(photo, pupils_px, nose=nose_px, name="astronaut").write(root / "a")
    im, pupils, nose = make_face(2)
    closed, _, _ = make_face(2, closed=True)
    make_bundle(im, pupils, nose=nose, eyes_closed=closed, name="synthetic-2").write(root / "b")
    return {"a": upload_bundle(server.url, root / "a"), "b": upload_bundle(server.url, root / "b")}


@pytest.fixture(scope="module")
def room_pages(server: Any, faces: dict[str, Any], browser: Any) -> Iterator[tuple[Any, Any]]:
    link = room_link(server.url, create_room(server.url, "two pages"))
    # Small windows: SwiftShader draws every pixel on the CPU, which two pages share.
    a = open_room_page(browser, link, faces["a"], viewport=(960, 640))
    b = open_room_page(browser, link, faces["b"], viewport=(960, 640))
    wait_members(a, 2)
    wait_members(b, 2)
    yield a, b
    a.context.close()
    b.context.close()


def slot_of(page: Any, avatar_id: str) -> int:
    for m in page.evaluate("mienTest.members()"):
        if m["avatarId"] == avatar_id:
            return int(m["slot"])
    raise AssertionError(f"{avatar_id} is not in the room on this page")


def fields_on(page: Any, avatar_id: str) -> dict[str, Any]:
    for m in page.evaluate("mienTest.members()"):
        if m["avatarId"] == avatar_id:
            return dict(m["fields"])
    raise AssertionError(avatar_id)


def wait_fields(page: Any, avatar_id: str, pred: Any, timeout_s: float = 5.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        f = fields_on(page, avatar_id)
        if pred(f):
            return f
        if time.monotonic() > deadline:
            raise AssertionError(f"{avatar_id} never reached the expected state: {f}")
        time.sleep(0.02)


@pytest.mark.timing  # a latency bound: run alone after the parallel part (tests/conftest.py)
def test_happy_on_a_shows_on_b_within_a_tick_and_a_frame(
    room_pages: tuple[Any, Any], faces: dict[str, Any], server: Any, tmp_path: Path
) -> None:
    a, b = room_pages
    a_id = faces["a"]["id"]
    slot = slot_of(b, a_id)
    size = int(b.evaluate("mienTest.tileSize()"))
    time.sleep(0.5)
    neutral_px = decode_pixels(b.evaluate(f"mienTest.tilePixels({slot})"), size)
    trials = []
    frames0, t0 = b.evaluate("mienTest.view().stage.frames"), time.monotonic()
    for _ in range(TRIALS):
        a.click("[data-expression=neutral]")
        wait_fields(b, a_id, lambda f: f["expressions"] == [])
        time.sleep(0.2 + 0.37 * random.random())  # land anywhere within a tick
        b.evaluate(f"() => {{ window.__watch = mienTest.watchExpression({a_id!r}, 'happy'); }}")
        a.click("[data-expression=happy]")
        seen = b.evaluate(
            "Promise.race([window.__watch, new Promise((_, no) => setTimeout(no, 5000))])"
        )
        clicked = a.evaluate("mienTest.lastClickAt")
        assert seen["drawn"] >= seen["received"] >= clicked
        assert seen["weight"] > 0
        trials.append(((seen["received"] - clicked) / 1000, (seen["drawn"] - clicked) / 1000))
    # B's frame interval while the trials ran (it varies with the load on the machine).
    frame_s = (time.monotonic() - t0) / max(1, b.evaluate("mienTest.view().stage.frames") - frames0)
    to_frame = sorted(t[0] for t in trials)
    to_drawn = sorted(t[1] for t in trials)
    budget = 1 / TICK_HZ + frame_s
    print(
        f"\nA clicks happy -> B receives the frame: median {to_frame[TRIALS // 2] * 1000:.1f} ms, "
        f"max {to_frame[-1] * 1000:.1f} ms; B draws A smiling: median "
        f"{to_drawn[TRIALS // 2] * 1000:.1f} ms, max {to_drawn[-1] * 1000:.1f} ms "
        f"({TRIALS} trials; tick {1000 / TICK_HZ:.1f} ms, B's frame {frame_s * 1000:.1f} ms)"
    )
    # The typical click lands on B's canvas within a tick plus a frame (and 50 ms for the
    # click handler, two websocket hops and three processes' event loops). On two shared
    # cores a single trial can stall for a scheduling slice; that stays well under 250 ms.
    median = to_drawn[TRIALS // 2]
    assert median <= budget + 0.05, f"median {median:.3f}s > {budget:.3f}s + 50 ms"
    assert to_drawn[-1] <= budget + 0.25, f"worst {to_drawn[-1]:.3f}s > {budget:.3f}s + 250 ms"

    # Settled, B's tile of A is the Python renderer's happy face at the same size.
    time.sleep(1.5)
    js = decode_pixels(b.evaluate(f"mienTest.tilePixels({slot})"), size)
    bundle_dir = tmp_path / "a"
    bundle_dir.mkdir()
    for name, url in faces["a"]["assets"].items():
        (bundle_dir / name).write_bytes(httpx.get(server.url + url).raise_for_status().content)
    r = FaceRenderer(create_context(), size)
    try:
        gpu = r.upload(Bundle.read(bundle_dir))
        happy = np.asarray(
            r.render_state(gpu, animation.state(r.lib, expressions={"happy": 1}), backdrop=True)
        )
    finally:
        r.release()
    mae = np.abs(js.astype(float) - happy.astype(float)).mean(axis=(0, 1))
    moved = np.abs(js.astype(float) - neutral_px.astype(float)).mean(axis=(0, 1))
    print(
        f"B's tile of A ({size}px) vs Python happy: MAE {mae.round(3)}; vs neutral {moved.round(3)}"
    )
    assert mae.max() <= 2.0
    assert moved.max() > 3 * mae.max(), "B's tile did not change from neutral"
    assert not errors_in(a) and not errors_in(b), (a.mien_logs, b.mien_logs)


# under make test's parallel part the page can miss its wait while two other workers load
# the 2 cores (seen once in 972); it passes alone
@pytest.mark.flaky(reruns=2)
def test_own_controls_reach_the_other_page(
    room_pages: tuple[Any, Any], faces: dict[str, Any]
) -> None:
    a, b = room_pages
    a_id, b_id = faces["a"]["id"], faces["b"]["id"]
    # Blink with the B key: both eyes close, then open again.
    a.locator("body").press("b")
    wait_fields(b, a_id, lambda f: f["eyes"] == [1, 1])
    wait_fields(b, a_id, lambda f: f["eyes"] == [0, 0])
    # Wink: one eye only; "left" as A sees its own tile (unmirrored: the face's right eye).
    a.click("#wink-left")
    wait_fields(b, a_id, lambda f: f["eyes"] == [0, 1])
    wait_fields(b, a_id, lambda f: f["eyes"] == [0, 0])
    # Two expressions at once from the weight sliders.
    a.click("[data-expression=neutral]")
    a.fill("[data-weight=surprise]", "0.6")
    a.fill("[data-weight=fear]", "0.4")
    f = wait_fields(b, a_id, lambda f: len(f["expressions"]) == 2)
    assert {int(i): round(w, 2) for i, w in f["expressions"]} == {2: 0.6, 3: 0.4}
    # Eye contact with B: A's gaze turns toward B's tile on A's screen.
    a.select_option("#gaze-mode", str(slot_of(a, b_id)))
    f = wait_fields(b, a_id, lambda f: abs(f["gaze"][0]) + abs(f["gaze"][1]) > 0.3)
    a_tile = a.evaluate(f"mienTest.view().stage.cssRect({slot_of(a, a_id)})")
    b_tile = a.evaluate(f"mienTest.view().stage.cssRect({slot_of(a, b_id)})")
    dx, dy = b_tile["x"] - a_tile["x"], b_tile["y"] - a_tile["y"]
    gx, gy = f["gaze"]
    assert (abs(gx) > 0.3) == (abs(dx) > 0) and (gx > 0) == (dx > 0), (f, a_tile, b_tile)
    assert (abs(gy) > 0.3) == (abs(dy) > 0) and (gy > 0) == (dy < 0), (f, a_tile, b_tile)
    a.select_option("#gaze-mode", "ahead")
    wait_fields(b, a_id, lambda f: f["gaze"] == [0, 0])
    # Head pose: drag A's own face to the right and up.
    box = a.locator(".stage-canvas").bounding_box()
    cx, cy = (
        box["x"] + a_tile["x"] + a_tile["size"] / 2,
        box["y"] + a_tile["y"] + a_tile["size"] / 2,
    )
    a.mouse.move(cx, cy)
    a.mouse.down()
    a.mouse.move(cx + 60, cy - 40, steps=6)
    a.mouse.up()
    f = wait_fields(b, a_id, lambda f: f["head"][0] > 10 and f["head"][1] > 5)
    a.dblclick(".stage-canvas", position={"x": a_tile["x"] + 20, "y": a_tile["y"] + 20})
    wait_fields(b, a_id, lambda f: f["head"] == [0, 0, 0])
    assert not errors_in(a) and not errors_in(b), (a.mien_logs, b.mien_logs)


def test_bandwidth_readout(room_pages: tuple[Any, Any], faces: dict[str, Any]) -> None:
    a, b = room_pages
    a.select_option("#gaze-mode", "pointer")
    for k in range(20):
        a.mouse.move(100 + 30 * k, 200 + 10 * (k % 3))
        time.sleep(0.05)
    rows = b.locator("#readout tbody tr")
    assert rows.count() == 2
    total = b.inner_text("#total-bps")
    print(
        f"\nB's readout while A's gaze follows the pointer: total {total}; "
        + "; ".join(rows.nth(i).inner_text().replace("\t", " ") for i in range(rows.count()))
    )
    assert total.endswith("B/s") and float(total.split()[0]) > 0
    a.select_option("#gaze-mode", "ahead")
