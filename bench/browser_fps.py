"""Frame rate of the room page in Chromium (SwiftShader, as the browser tests run it) at
1280×800 while bots drive every avatar with the ``continuous`` script (every tracked field
changes every tick, 30 Hz), for the web client's two ways of drawing the room, side by
side in the same run and page (``Stage.usePath`` switches; ``?stage=tiles|grid`` in the
URL picks the first): ``tiles`` (``?stage=tiles``: every tile drawn alone every frame) and
``grid`` (the default: instanced draws of the tiles that changed, textures shrunk to the
tiles' size). A real ``mien serve`` (store seeded with fitted synthetic faces), one bot
connection driving all N avatars, the page a watcher (join token without avatars).
Per path and N it prints: fps (median of 1 s windows of requestAnimationFrame callbacks),
p95 frame time (rAF interval), stalls (intervals > 250 ms), and the page's main-thread
busy share (Chrome's Performance.getMetrics TaskDuration over the window), and the CPU
time of Chromium's GPU process (where SwiftShader rasterises) per frame. Beside them, per
N, the floor: the same browser presenting a bare WebGL 2 canvas of the room canvas's size,
only cleared each frame (no draw) -- what the browser costs before mien draws anything.
Usage: ``python bench/browser_fps.py [--avatars 20 50] [--seconds 10] [--paths tiles grid]
[--shots DIR] [--breakdown]`` (``--shots`` saves a 1280×800 screenshot per path and N;
``--breakdown`` adds the grid with each of its passes left out in turn, and the page
with none drawn: see BREAKDOWN)."""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests" / "e2e"), str(ROOT / "tests")]  # and serve_process

from browser_helpers import (  # noqa: E402
    SECRET,
    ServerProcess,
    launch_browser,
    playwright_or_skip,
)

FACES = 5  # distinct synthetic faces, cycled over the avatars
TICK_HZ = 30.0

# The floor: a page holding only a WebGL 2 canvas of the room's canvas size, cleared to a new
# colour every frame (no draw): what Chromium and SwiftShader cost to present that canvas at
# all. Run beside the room's paths, it says how much of a frame is mien's drawing.
FLOOR_PAGE = b"""<!doctype html><html><body style="margin:0">
<canvas id="c"></canvas><script>
const q = new URLSearchParams(location.search), c = document.getElementById("c");
c.width = +q.get("w"); c.height = +q.get("h");
const gl = c.getContext("webgl2", {antialias: false, premultipliedAlpha: false,
  preserveDrawingBuffer: true});
window.__fps = []; let k = 0;
(function tick(ts) { window.__fps.push(ts); k += 1;
  gl.clearColor((k % 7) / 7, 0.3, 0.5, 1); gl.clear(gl.COLOR_BUFFER_BIT);
  requestAnimationFrame(tick); })(performance.now());
</script></body></html>"""

# rAF timestamps into window.__fps (installed before the page's scripts run)
RAF_PROBE = """window.__fps = []; (function tick(ts) { window.__fps.push(ts);
  if (window.__fps.length > 100000) window.__fps.splice(0, 50000);
  requestAnimationFrame(tick); })(performance.now());"""


async def seed(data_dir: Path, n: int) -> tuple[str, list[str]]:
    """One room and ``n`` avatars (FACES fitted faces, cycled) in the store of a server
    about to start; -> (room id, avatar ids)."""
    from mien_client.bot import synthetic_photo
    from mien_face.fit import fit_photo
    from mien_server.routers import images
    from mien_server.settings import Settings
    from mien_server.store import Store

    fitted = []
    for k in range(FACES):
        png, pupils, closed = synthetic_photo(k)
        bundle = await asyncio.to_thread(fit_photo, png, pupils, eyes_closed=closed, name=f"f{k}")
        fitted.append(await asyncio.to_thread(images.fitted, bundle))
    store = Store(Settings(data_dir=data_dir, secret=SECRET).db_url())
    await store.open()
    try:
        room, _ = await store.create_room("fps", 5000)
        ids = []
        for i in range(n):
            f = fitted[i % FACES]
            rec, _ = await store.create_avatar(
                f"bot{i}", f.files, uvset=f.uvset, meta=f.meta, texture_size=f.texture_size
            )
            ids.append(rec.id)
    finally:
        await store.close()
    return room.id, ids


class Bots:
    """One websocket driving every avatar of the room with the continuous script."""

    def __init__(self, url: str, room: str, avatars: list[str]) -> None:
        from websockets.sync.client import connect

        from mien_protocol.codec import PROTOCOL_VERSION, decode_control, encode_control
        from mien_protocol.messages import Hello, Roster
        from mien_server import auth

        token = auth.sign(SECRET, "join", room, avatars, ttl_s=3600.0)
        # entered by hand: the connection outlives this constructor (closed in close())
        self._cm = connect(url.replace("http", "ws", 1) + f"/ws?token={token}", max_size=None)
        self.ws = self._cm.__enter__()
        self.ws.send(encode_control(Hello(PROTOCOL_VERSION, token)))
        self.slots: list[int] = []
        deadline = time.monotonic() + 30
        while len(self.slots) < len(avatars) and time.monotonic() < deadline:
            msg = self.ws.recv(timeout=10)
            if isinstance(msg, str):
                r = decode_control(msg)
                if isinstance(r, Roster) and r.driven:
                    self.slots = list(r.driven)
        if len(self.slots) < len(avatars):
            raise RuntimeError(f"the bots drive {len(self.slots)} of {len(avatars)} avatars")
        self.stop = threading.Event()
        threading.Thread(target=self._drain, daemon=True).start()
        self.sender = threading.Thread(target=self._drive, daemon=True)
        self.sender.start()

    def _drain(self) -> None:
        try:
            for _ in self.ws:
                pass
        except Exception:
            pass

    def _drive(self) -> None:
        from mien_client.scripts import continuous
        from mien_protocol.codec import encode
        from mien_protocol.messages import StateUpdate

        scripts = [continuous(seed=s, tick_hz=TICK_HZ) for s in range(len(self.slots))]
        t0 = time.monotonic()
        k = 0
        while not self.stop.is_set():
            for slot, script in zip(self.slots, scripts, strict=True):
                self.ws.send(encode(StateUpdate(slot, next(script).fields)))
            k += 1
            wait = t0 + k / TICK_HZ - time.monotonic()
            if wait > 0:
                self.stop.wait(wait)
            elif wait < -1:  # fell a second behind (a loaded machine): skip ahead
                t0, k = time.monotonic(), 0

    def close(self) -> None:
        self.stop.set()
        self.sender.join(5)
        self._cm.__exit__(None, None, None)


def wait_drawn(page: Any, n: int, logs: list[str], limit_s: float = 300) -> None:
    deadline = time.monotonic() + limit_s
    last = None
    while True:
        got = page.evaluate(
            """(() => { try { const m = mienTest.members();
            return m.filter((x) => x.drawn).length; } catch { return -1; } })()"""
        )
        if got == n:
            return
        if got != last:
            print(f"  {got} of {n} faces drawn", file=sys.stderr, flush=True)
            last = got
        if time.monotonic() > deadline:
            raise RuntimeError(f"{got} of {n} faces drawn in {limit_s:.0f} s; log: {logs[-10:]}")
        time.sleep(0.25)


def open_room(browser: Any, url: str, n: int) -> Any:
    """The watcher's page, every face drawn."""
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    context.add_init_script(RAF_PROBE)
    page = context.new_page()
    logs: list[str] = []
    page.on("console", lambda m: logs.append(f"{m.type}: {m.text}"))
    page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
    page.goto(url)
    wait_drawn(page, n, logs)
    return page


def gpu_cpu_s() -> float:
    """CPU seconds so far of this run's Chromium GPU process (SwiftShader rasterises
    there): a cost per frame that a loaded machine's scheduling hides less than fps."""
    import psutil

    total = 0.0
    for proc in psutil.Process().children(recursive=True):
        try:
            if "--type=gpu-process" in proc.cmdline():
                t = proc.cpu_times()
                total += t.user + t.system
        except psutil.Error:
            pass
    return total


# --breakdown: the grid path with some of its passes left out, to say what each costs.
# The page's WebGL calls are wrapped (instrumentation of this bench only, not the client's
# code): the cell pass is the grid's one drawArraysInstanced, the pupil pass the
# drawElementsInstanced of the eye triangles, every other one a face pass. "page only"
# leaves out every pass and clears the canvas instead: the tiles still advance, the
# canvas still changes every frame, so what is left is what the page costs (uploads,
# compositing the page over the changed canvas, presenting it) before a face is drawn.
PASSES = ("cell", "pupil", "face")
BREAKDOWN = [
    ("grid", ()),
    ("grid, no cell pass", ("cell",)),
    ("grid, no pupil pass", ("pupil",)),
    ("grid, no face pass", ("face",)),
    ("page only (a clear, no pass)", (*PASSES, "clear")),
]
SKIP_PASSES = """(skip) => { const st = mienTest.view().stage, gl = st.gl;
  window.__skip = new Set(skip);
  if (gl.__skipWrapped) return; gl.__skipWrapped = true;
  const eyes = st.renderer.mesh.eyeIndex.length;
  const dai = gl.drawArraysInstanced.bind(gl), dei = gl.drawElementsInstanced.bind(gl);
  gl.drawArraysInstanced = (...a) => {
    if (!window.__skip.has("cell")) return dai(...a);
    if (window.__skip.has("clear")) {
      gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT); }
  };
  gl.drawElementsInstanced = (mode, count, type, offset, n) => {
    if (!window.__skip.has(count === eyes ? "pupil" : "face")) dei(mode, count, type, offset, n);
  };
}"""


def measure(
    page: Any, path: str, seconds: float, shot: Path | None, skip: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Switch the page to ``path`` (its faces stay loaded), then measure a window
    (``skip``: the grid passes left out, --breakdown)."""
    page.evaluate(f"mienTest.view().stage.usePath({path!r})")
    if skip or page.evaluate("window.__skip !== undefined"):
        page.evaluate(SKIP_PASSES, list(skip))
    time.sleep(2.0)  # past the switch's texture uploads
    cdp = page.context.new_cdp_session(page)
    cdp.send("Performance.enable")

    def busy() -> float:
        m = {x["name"]: x["value"] for x in cdp.send("Performance.getMetrics")["metrics"]}
        return float(m["TaskDuration"])

    start = page.evaluate("window.__fps.length")
    g0 = gpu_cpu_s()
    b0, w0 = busy(), time.monotonic()
    time.sleep(seconds)
    b1, w1 = busy(), time.monotonic()
    g1 = gpu_cpu_s()
    ts: list[float] = page.evaluate(f"window.__fps.slice({start})")
    tile = page.evaluate("mienTest.tileSize()")
    canvas = page.evaluate(
        "[mienTest.view().stage.canvas.width, mienTest.view().stage.canvas.height]"
    )
    if shot is not None:
        page.screenshot(path=str(shot))
    cdp.detach()
    return summarise(ts, seconds) | {
        "path": path,
        "tile_px": tile,
        "canvas": canvas,
        "busy_pct": 100 * (b1 - b0) / (w1 - w0),
        "gpu_ms_per_frame": 1000 * (g1 - g0) / max(1, len(ts)),
    }


def summarise(ts: list[float], seconds: float) -> dict[str, Any]:
    """fps (median of 1 s windows), p95 frame interval, stalls, frames, from rAF times."""
    gaps = [b - a for a, b in itertools.pairwise(ts)]
    starts = range(int(ts[0]), int(ts[-1]) - 999, 1000) if ts else range(0)
    windows = [sum(1 for t in ts if a <= t < a + 1000) for a in starts]
    gaps.sort()
    return {
        "fps_median": statistics.median(windows) if windows else len(ts) / seconds,
        "p95_ms": gaps[int(0.95 * (len(gaps) - 1))] if gaps else float("nan"),
        "stalls": sum(1 for g in gaps if g > 250),
        "frames": len(ts),
    }


def floor(browser: Any, canvas: list[int], seconds: float) -> dict[str, Any]:
    """The floor (FLOOR_PAGE) for a canvas of this size, in the same browser and viewport."""
    import http.server

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("content-type", "text/html")
            self.send_header("content-length", str(len(FLOOR_PAGE)))
            self.end_headers()
            self.wfile.write(FLOOR_PAGE)

        def log_message(self, *a: Any) -> None:
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    try:
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{httpd.server_address[1]}/?w={canvas[0]}&h={canvas[1]}")
        time.sleep(1.5)
        start = page.evaluate("window.__fps.length")
        g0 = gpu_cpu_s()
        time.sleep(seconds)
        g1 = gpu_cpu_s()
        ts: list[float] = page.evaluate(f"window.__fps.slice({start})")
    finally:
        context.close()
        httpd.shutdown()
    return summarise(ts, seconds) | {
        "path": "floor",
        "canvas": canvas,
        "gpu_ms_per_frame": 1000 * (g1 - g0) / max(1, len(ts)),
    }


def server(data_dir: Path, n: int) -> ServerProcess:
    """``mien serve`` on the seeded store; the bots' one connection may send N avatars'
    updates (the per-connection rate limit is per avatar: 90/s each, as mien loadtest)."""
    os.environ["MIEN_RATE_PER_S"] = str(90 * n)
    os.environ["MIEN_RATE_BURST"] = str(120 * n)
    srv = ServerProcess(data_dir, tick_hz=TICK_HZ)
    try:
        srv.start(timeout_s=60)
    except BaseException:
        srv.stop()  # one that never answered is still running
        raise
    return srv


def off_loop(coro: Any) -> Any:
    """asyncio.run on a thread of its own (Playwright's sync API holds this one's loop)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as ex:
        return ex.submit(asyncio.run, coro).result()


def run_room(
    browser: Any,
    n: int,
    paths: list[str],
    seconds: float,
    shots: Path | None,
    breakdown: bool = False,
) -> list[dict[str, Any]]:
    """One server and room of ``n`` bot-driven avatars; each path measured in turn."""
    from mien_server import auth

    rows = []
    with tempfile.TemporaryDirectory(prefix="mien-fps-") as tmp:
        room, ids = off_loop(seed(Path(tmp), n))
        srv = server(Path(tmp), n)
        bots = None
        try:
            bots = Bots(srv.url, room, ids)
            watch = auth.sign(SECRET, "join", room, [], ttl_s=3600.0)
            # one page (its faces loaded once), the paths in turn: ?stage= picks the first
            page = open_room(browser, f"{srv.url}/?stage={paths[0]}#room={room}&token={watch}", n)
            runs = [(path, path, ()) for path in paths]
            if breakdown:
                runs += [(label, "grid", skip) for label, skip in BREAKDOWN[1:]]
            for label, path, skip in runs:
                name = label.split(" (")[0].replace(", ", "-").replace(" ", "-")
                shot = shots / f"room-{n}-{name}.png" if shots else None
                r = measure(page, path, seconds, shot, skip)
                r["path"] = label
                r["avatars"] = n
                rows.append(r)
                print(
                    f"N={n:3d} {r['path']:28s} tile {r['tile_px']:3d}px: "
                    f"{r['fps_median']:5.1f} fps median, p95 frame {r['p95_ms']:6.1f} ms, "
                    f"stalls>250ms {r['stalls']:2d}, main thread {r['busy_pct']:4.1f} % busy, "
                    f"GPU process {r['gpu_ms_per_frame']:5.1f} ms CPU/frame ({r['frames']} frames)",
                    flush=True,
                )
            page.context.close()
            r = floor(browser, rows[-1]["canvas"], seconds) | {"avatars": n}
            rows.append(r)
            print(
                f"N={n:3d} floor (canvas {r['canvas'][0]}x{r['canvas'][1]} only cleared): "
                f"{r['fps_median']:5.1f} fps median, p95 frame {r['p95_ms']:6.1f} ms, "
                f"GPU process {r['gpu_ms_per_frame']:5.1f} ms CPU/frame ({r['frames']} frames)",
                flush=True,
            )
        finally:
            if bots is not None:
                bots.close()
            srv.stop()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--avatars", type=int, nargs="+", default=[20, 50])
    ap.add_argument("--seconds", type=float, default=10.0, help="measured window per path")
    ap.add_argument("--paths", nargs="+", default=["tiles", "grid"], choices=["tiles", "grid"])
    ap.add_argument("--shots", type=Path, help="save a screenshot per path and N here")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    ap.add_argument(
        "--breakdown",
        action="store_true",
        help="also the grid with each pass left out, and the page with no pass (what each costs)",
    )
    args = ap.parse_args()
    if any(not 1 <= n <= 200 for n in args.avatars):
        ap.error("--avatars: 1..200")
    if not 1 <= args.seconds <= 120:
        ap.error("--seconds: 1..120")
    if args.shots:
        args.shots.mkdir(parents=True, exist_ok=True)
    rows = []
    sync_playwright = playwright_or_skip()
    with sync_playwright() as p:
        browser = launch_browser(p)
        try:
            for n in args.avatars:
                rows += run_room(browser, n, args.paths, args.seconds, args.shots, args.breakdown)
        finally:
            browser.close()
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
