"""Bytes per avatar per receiver when a browser drives its avatar: a real server (`mien
serve`), Chromium with fake camera and microphone devices, and a receive-only member
(mien_client's RoomClient) counting what reaches it (websocket payload + 2-byte frame
header). Sources: a still face (one neutral frame under sensor noise, looped, after the
tracker learnt it), the
voice (tone bursts, 0.35 s in every 0.8 s) and the camera clip of tests/e2e/
test_browser_drive.py (neutral, happy, blink, surprise, a head turn). Prints a table.
Usage: ``python bench/browser_drive_bytes.py [--seconds 20]``."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests" / "e2e"), str(ROOT / "tests")]  # and serve_process

from browser_helpers import (  # noqa: E402
    create_room,
    open_room_page,
    running_server,
    upload_bundle,
    wait_members,
)
from test_browser_drive import CLIP, Watcher, launch, write_bursts, write_clip  # noqa: E402

from mien_face.bundle import make_bundle  # noqa: E402
from mien_face.demo import PORTRAITS, portrait_path  # noqa: E402
from mien_face.images import load_image  # noqa: E402


def in_room(srv: Any, br: Any, bundle: Path) -> tuple[Any, Watcher]:
    face = upload_bundle(srv.url, bundle)
    made = create_room(srv.url, "bench")
    watcher = Watcher(srv.url, made)
    page = open_room_page(br, f"{srv.url}/#room={made['id']}&invite={made['invite_token']}", face)
    wait_members(page, 1, timeout_s=60)
    return page, watcher


def camera_on(page: Any) -> None:
    page.click("#drive-camera")
    page.wait_for_function(
        "document.getElementById('drive-status').textContent.includes('Tracking')", timeout=90_000
    )


def window(watcher: Watcher, seconds: float) -> float:
    t0 = time.monotonic()
    time.sleep(seconds)
    return watcher.rate(t0, time.monotonic())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="window per source")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    rows: list[tuple[str, float, str]] = []
    with tempfile.TemporaryDirectory() as tmp_s, sync_playwright() as p:
        tmp = Path(tmp_s)
        _, _, pupils, nose = PORTRAITS["astronaut"]
        photo = load_image(portrait_path("astronaut"))
        make_bundle(photo, pupils, nose=nose, name="astronaut").write(tmp / "bundle")
        wav = write_bursts(tmp / "talk.wav")
        # 3 s of one neutral frame under a sensor's noise (sigma 4 of 255 on the luma)
        still = write_clip(tmp / "bundle", tmp / "still.y4m", [(3.0, "neutral", {})], noise=4.0)
        clip = write_clip(tmp / "bundle", tmp / "clip.y4m")
        with running_server(tmp / "server") as srv:
            br = launch(p, still, wav)
            page, watcher = in_room(srv, br, tmp / "bundle")
            camera_on(page)
            time.sleep(1.0)
            rows.append(("camera, still face", window(watcher, args.seconds), ""))
            fps = page.evaluate("window.mienDrive.stats.fps")
            page.click("#drive-camera")
            page.click("#drive-voice")
            time.sleep(1.0)
            rows.append(("voice (bursts)", window(watcher, args.seconds), "mouth only"))
            watcher.close()
            br.close()
            br = launch(p, clip, wav)
            page, watcher = in_room(srv, br, tmp / "bundle")
            camera_on(page)
            clip_s = sum(s for s, _, _ in CLIP)
            rows.append(("camera clip (one pass)", window(watcher, clip_s), f"{clip_s:.0f} s"))
            fps2 = page.evaluate("window.mienDrive.stats.fps")
            backend = page.evaluate("window.mienDrive.stats.backend")
            watcher.close()
            br.close()
    print("| source | B/s per avatar per receiver | note |")
    print("|---|---:|---|")
    for name, rate, note in rows:
        print(f"| {name} | {rate:.1f} | {note} |")
    print(f"tracker: {backend}, {fps:.1f} fps (still), {fps2:.1f} fps (clip)")


if __name__ == "__main__":
    main()
