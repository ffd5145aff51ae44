"""Helpers for the browser tests: a real mien server in its own process on an ephemeral
port (stoppable and restartable on the same port and data folder), Debian's Chromium
through Playwright with WebGL 2 on SwiftShader, and the REST calls that make avatars,
rooms and join tokens. In CI (``CI=true``) a missing browser is a failure; elsewhere the
tests skip and say why."""

from __future__ import annotations

import base64
import json
import os
import shutil
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from serve_process import ServeProcess, free_port

# Debian's package `chromium`; MIEN_CHROMIUM names another binary
CHROMIUM = os.environ.get("MIEN_CHROMIUM") or "/usr/bin/chromium"
CHROMIUM_MISSING = f"{CHROMIUM} is missing"  # every skip for want of it says this
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]
SECRET = "browser-tests-secret-0123456789abcdef"
BUNDLE_FILES = (
    "texture.png",
    "closed.png",
    "pupil.png",
    "eyeball.png",
    "pupil_mask.png",
    "hole_mask.png",
    "uvset.json",
    "avatar.json",
    "wrinkles.png",
    "backdrop.png",
    "mouth_open.png",
)


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() == "true"


def need(condition: bool, reason: str) -> None:
    """Fail in CI, skip (printing the reason) elsewhere, when ``condition`` is false."""
    if condition:
        return
    if in_ci():
        pytest.fail(f"CI=true but {reason}")
    print(f"SKIP: {reason}", file=sys.stderr)
    pytest.skip(reason)


class ServerProcess:
    """``mien serve --host 127.0.0.1`` in a child process (serve_process.ServeProcess) with
    this suite's secret and ``tick_hz``: ``stop()`` and ``start()`` again run it on the
    same port and data folder, its log (data_dir/server.log) kept across restarts."""

    def __init__(self, data_dir: Path, port: int | None = None, tick_hz: float = 30.0) -> None:
        self.data_dir = data_dir
        self.port = port or free_port()
        self.tick_hz = tick_hz
        self.log = data_dir / "server.log"
        self.child: ServeProcess | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 30.0) -> None:
        """Start it and wait for /healthz (RuntimeError, with the log's tail, if it exits
        or does not answer within ``timeout_s``); ``stop()`` it even then."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.child = ServeProcess.spawn(
            self.data_dir,
            self.log,
            name="mien serve (browser tests)",
            port=self.port,
            args=["--host", "127.0.0.1"],
            settings={"secret": SECRET, "tick_hz": str(self.tick_hz)},
            append=True,
        )
        self.child.wait_ready(timeout_s)

    def stop(self) -> None:
        if self.child is not None:
            self.child.stop(grace=10.0)
        self.child = None


@contextmanager
def running_server(data_dir: Path, tick_hz: float = 30.0) -> Iterator[ServerProcess]:
    srv = ServerProcess(data_dir, tick_hz=tick_hz)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def launch_browser(playwright: Any) -> Any:
    need(Path(CHROMIUM).exists(), f"{CHROMIUM} is missing (apt-get install chromium)")
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


def playwright_or_skip() -> Any:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        need(False, "the Python package 'playwright' is not installed")
        raise
    return sync_playwright


def open_page(browser: Any, url: str) -> Any:
    """A page at ``url`` whose console errors and page errors are collected in .mien_logs."""
    page = browser.new_page(viewport={"width": 1200, "height": 900})
    logs: list[str] = []
    page.on("console", lambda m: logs.append(f"{m.type}: {m.text}"))
    page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
    page.mien_logs = logs
    page.goto(url)
    page.wait_for_function("window.mienTest !== undefined", timeout=30_000)
    return page


# -- REST -------------------------------------------------------------------------------


def upload_bundle(base: str, bundle_dir: Path, name: str | None = None) -> dict[str, Any]:
    """POST a bundle folder to /api/avatars/bundle; the created avatar (with owner_token)."""
    files = [
        ("files", (n, (bundle_dir / n).read_bytes(), "application/octet-stream"))
        for n in BUNDLE_FILES
        if (bundle_dir / n).exists()
    ]
    data = {"name": name} if name else {}
    r = httpx.post(f"{base}/api/avatars/bundle", files=files, data=data, timeout=60)
    r.raise_for_status()
    out: dict[str, Any] = r.json()
    return out


def create_room(base: str, name: str, max_members: int | None = None) -> dict[str, Any]:
    body: dict[str, Any] = {"name": name}
    if max_members is not None:
        body["max_members"] = max_members
    r = httpx.post(f"{base}/api/rooms", json=body, timeout=10)
    r.raise_for_status()
    out: dict[str, Any] = r.json()
    return out


def room_link(base: str, room: dict[str, Any]) -> str:
    """The web client's invite link for ``room`` on this server."""
    return f"{base}/#room={room['id']}&invite={room['invite_token']}"


def decode_pixels(b64: str, size: int) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), np.uint8).reshape(size, size, 4)


def copy_bundle(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, dirs_exist_ok=True)
    return dst


def open_room_page(
    browser: Any,
    url: str,
    face: dict[str, Any] | None = None,
    viewport: tuple[int, int] = (1280, 800),
    scale: float | None = None,
    ready_ms: float = 30_000,
    before: Any = None,
) -> Any:
    """A page in a fresh browser context (its own localStorage) at ``url``; ``face`` (an
    avatar as the REST API created it) is saved there as this browser's chosen face;
    ``scale`` is the device pixel ratio (0.5: zoomed out to 50 %); ``ready_ms`` how long
    the page may take to expose ``window.mienTest``; ``before(page)`` runs before the
    page loads (listeners that must see everything the page does)."""
    size = {"width": viewport[0], "height": viewport[1]}
    if scale is None:
        context = browser.new_context(viewport=size)
    else:
        context = browser.new_context(viewport=size, device_scale_factor=scale)
    if face is not None:
        saved = {"id": face["id"], "name": face["name"], "owner_token": face["owner_token"]}
        context.add_init_script(
            f"""localStorage.setItem("mien.faces", JSON.stringify([{json.dumps(saved)}]));
            localStorage.setItem("mien.face", {json.dumps(face["id"])});"""
        )
    page = context.new_page()
    logs: list[str] = []
    page.on("console", lambda m: logs.append(f"{m.type}: {m.text}"))
    page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
    page.mien_logs = logs
    if before is not None:
        before(page)
    page.goto(url)
    page.wait_for_function("window.mienTest !== undefined", timeout=ready_ms)
    return page


def wait_members(page: Any, n: int, timeout_s: float = 20.0) -> list[dict[str, Any]]:
    """Wait until the page shows ``n`` members, each with its face loaded and drawn."""
    try:
        page.wait_for_function(
            f"""(() => {{ try {{ const m = mienTest.members();
                return m.length === {n} && m.every((x) => x.drawn); }}
                catch {{ return false; }} }})()""",
            timeout=timeout_s * 1000,
        )
    except Exception as e:
        state = page.evaluate(
            """(() => { let m; try { m = mienTest.members(); } catch (e) { m = e.message; }
            return { members: m, status: document.getElementById("status").textContent,
                     message: document.getElementById("message").textContent }; })()"""
        )
        raise AssertionError(f"{n} members never drawn: {state}; log {page.mien_logs}") from e
    members: list[dict[str, Any]] = page.evaluate("mienTest.members()")
    return members


def errors_in(page: Any) -> list[str]:
    return [e for e in page.mien_logs if e.startswith(("error", "pageerror"))]


class Bot:
    """A scripted member driving one avatar over a real websocket (``mien_protocol``),
    draining what the server sends on a thread so it never counts as a slow consumer."""

    def __init__(self, base: str, room: dict[str, Any], avatar: dict[str, Any]) -> None:
        import threading

        from websockets.sync.client import connect

        from mien_protocol.codec import PROTOCOL_VERSION, decode_control, encode_control
        from mien_protocol.messages import Claim, Hello, Roster

        r = httpx.post(
            f"{base}/api/rooms/{room['id']}/tokens",
            json={
                "invite": room["invite_token"],
                "avatars": [{"id": avatar["id"], "owner_token": avatar["owner_token"]}],
            },
            timeout=10,
        )
        token = r.raise_for_status().json()["token"]
        # Entered by hand: the connection outlives this constructor (closed in close()).
        self._cm = connect(base.replace("http", "ws", 1) + f"/ws?token={token}")
        self.ws = self._cm.__enter__()
        claim = Claim(avatar["id"], avatar["owner_token"])
        self.ws.send(encode_control(Hello(PROTOCOL_VERSION, token, (claim,))))
        self.slot = -1
        while self.slot < 0:
            msg = self.ws.recv(timeout=10)
            if isinstance(msg, str):
                roster = decode_control(msg)
                if isinstance(roster, Roster) and roster.driven:
                    self.slot = roster.driven[0]
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        try:
            for _ in self.ws:
                pass
        except Exception:
            pass

    def set(self, **fields: Any) -> None:
        """Send a StateUpdate: expressions={id: weight}, eyes, gaze, head, wrinkle."""
        from mien_protocol.codec import encode
        from mien_protocol.messages import Fields, StateUpdate

        if "expressions" in fields:
            fields["expressions"] = tuple(sorted(fields["expressions"].items()))
        self.ws.send(encode(StateUpdate(self.slot, Fields(**fields))))

    def close(self) -> None:
        self._cm.__exit__(None, None, None)
