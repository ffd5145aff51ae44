"""What this machine's kernel alone can move for one big room: the floor under any server.

    .venv/bin/python bench/wire_floor.py                        # N = 1000, mien measured first
    .venv/bin/python bench/wire_floor.py --receivers 200 --no-mien --frame-bytes 2800

A room of N members at full rate is, on the wire, one frame of F bytes written to each of
N TCP sockets 30 times a second, and a small upload read from each of them 30 times a
second. This bench does only that, with no websocket, no protocol and no room: one sender
process (the server's place) that, on a 30 Hz grid, writes the same F bytes to every
socket (a socket still holding part of the last frame is skipped, as mien skips a member
that lags) and reads whatever uploads came; and reader processes (the bots' place) that
send a U-byte upload per socket per tick and read everything. Python's share of it is a
loop of ``send``/``recv`` calls (about a microsecond each), so what it measures is the
kernel's loopback TCP cost (copies, segments, wake-ups) on these cores.

First (unless ``--no-mien``) it runs ``mien loadtest --spawn --avatars N --script
continuous`` and takes F from what that run's receivers read (websocket bytes per frame),
so the two rows are the same traffic; then the floor. Per row: frames a second per
receiver (min, p50), largest gap per receiver in ticks (p50, max), delivered MB/s, the
sender's (server's) and the readers' (bots') CPU in cores, user and system apart."""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import os
import selectors
import socket
import statistics
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
TICK_HZ = 30.0


def cpu() -> tuple[float, float]:
    t = os.times()
    return t.user, t.system


def sender_main(port_q: Any, n: int, frame_bytes: int, hz: float, stop_at: Any, out: Any) -> None:
    ls = socket.socket()
    ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    ls.bind(("127.0.0.1", 0))
    ls.listen(4096)
    port_q.put(ls.getsockname()[1])
    socks = []
    for _ in range(n):
        s, _ = ls.accept()
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        socks.append(s)
    sel = selectors.DefaultSelector()
    for s in socks:
        sel.register(s, selectors.EVENT_READ)
    frame = bytes(frame_bytes)
    pending: dict[socket.socket, memoryview] = {}
    buf = bytearray(1 << 16)
    sent = skipped = 0
    due = time.monotonic()
    c0 = None
    while stop_at.value == 0 or time.monotonic() < stop_at.value:
        now = time.monotonic()
        if c0 is None and stop_at.value:
            c0, w0, sent, skipped = cpu(), now, 0, 0
        if now >= due:
            due = max(due + 1 / hz, now)
            for s in socks:
                rest = pending.get(s)
                if rest is not None:
                    try:
                        k = s.send(rest)
                    except BlockingIOError:
                        k = 0
                    if k < len(rest):
                        pending[s] = rest[k:]
                        skipped += 1
                        continue
                    del pending[s]
                try:
                    k = s.send(frame)
                except BlockingIOError:
                    k = 0
                if k < frame_bytes:
                    pending[s] = memoryview(frame)[k:]
                sent += 1
        for key, _ in sel.select(max(0.0, due - time.monotonic())):
            with contextlib.suppress(BlockingIOError):
                key.fileobj.recv_into(buf)  # type: ignore[union-attr]
    c1, w1 = cpu(), time.monotonic()
    assert c0 is not None
    out.put({"sent": sent, "skipped": skipped, "user": c1[0] - c0[0], "sys": c1[1] - c0[1],
             "wall": w1 - w0})  # fmt: skip
    for s in socks:
        s.close()


def reader_main(
    port: int, n: int, upload_bytes: int, hz: float, t0: Any, stop_at: Any, ready: Any, out: Any
) -> None:
    socks = []
    for _ in range(n):
        s = socket.create_connection(("127.0.0.1", port))
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        socks.append(s)
    ready.set()
    sel = selectors.DefaultSelector()
    for i, s in enumerate(socks):
        sel.register(s, selectors.EVENT_READ, i)
    got = [0] * n
    last = [0.0] * n
    gap = [0.0] * n
    buf = bytearray(1 << 18)
    up = bytes(upload_bytes)
    due = time.monotonic()
    measuring = False
    c0 = (0.0, 0.0)
    while True:
        now = time.monotonic()
        if not measuring and t0.value and now >= t0.value:
            measuring, c0 = True, cpu()
            got, last, gap = [0] * n, [now] * n, [0.0] * n
        if measuring and now >= stop_at.value:
            break
        if now >= due:
            due = max(due + 1 / hz, now)
            for s in socks:
                with contextlib.suppress(BlockingIOError):
                    s.send(up)
        for key, _ in sel.select(max(0.0, due - time.monotonic())):
            i = key.data
            try:
                k = key.fileobj.recv_into(buf)  # type: ignore[union-attr]
            except BlockingIOError:
                continue
            if measuring:
                t = time.monotonic()
                got[i] += k
                gap[i] = max(gap[i], t - last[i])
                last[i] = t
    end = time.monotonic()
    gap = [max(g, end - t) for g, t in zip(gap, last, strict=True)]
    c1 = cpu()
    out.put({"got": got, "gap": gap, "user": c1[0] - c0[0], "sys": c1[1] - c0[1]})
    for s in socks:
        s.close()


def floor(
    n: int, frame_bytes: int, upload_bytes: int, readers: int, seconds: float
) -> dict[str, Any]:
    ctx = multiprocessing.get_context("spawn")
    port_q, out = ctx.Queue(), ctx.Queue()
    t0, stop_at = ctx.Value("d", 0.0), ctx.Value("d", 0.0)
    snd = ctx.Process(target=sender_main, args=(port_q, n, frame_bytes, TICK_HZ, stop_at, out))
    snd.start()
    port = port_q.get(timeout=30)
    shares = [n // readers + (1 if k < n % readers else 0) for k in range(readers)]
    ready = [ctx.Event() for _ in shares]
    procs = [
        ctx.Process(
            target=reader_main, args=(port, m, upload_bytes, TICK_HZ, t0, stop_at, ready[k], out)
        )
        for k, m in enumerate(shares)
    ]
    for p in procs:
        p.start()
    for ev in ready:
        if not ev.wait(60):
            raise RuntimeError("the readers did not connect in 60 s")
    start = time.monotonic() + 2.0  # settle
    t0.value, stop_at.value = start, start + seconds
    results = [out.get(timeout=seconds + 60) for _ in range(readers + 1)]
    for p in [snd, *procs]:
        p.join(10)
    srv = next(r for r in results if "sent" in r)
    rd = [r for r in results if "got" in r]
    fps = sorted(g / frame_bytes / seconds for r in rd for g in r["got"])
    gaps = sorted(g * TICK_HZ for r in rd for g in r["gap"])
    return {
        "fps_min": fps[0],
        "fps_p50": statistics.median(fps),
        "gap_p50": statistics.median(gaps),
        "gap_max": gaps[-1],
        "mb_s": sum(sum(r["got"]) for r in rd) / seconds / 1e6,
        "srv_user": srv["user"] / srv["wall"],
        "srv_sys": srv["sys"] / srv["wall"],
        "bots_user": sum(r["user"] for r in rd) / seconds,
        "bots_sys": sum(r["sys"] for r in rd) / seconds,
        "skipped_share": srv["skipped"] / max(1, srv["sent"] + srv["skipped"]),
    }


def mien_row(n: int, seconds: float) -> tuple[dict[str, Any], int]:
    sys.path.insert(0, str(REPO / "loadtest"))
    from mien_loadtest import runner

    doc = runner.run(
        runner.Options(avatars=n, script="continuous", duration=seconds, spawn=True, progress=False)
    )
    rf = doc["receivers_frames"]
    # what one receiver read a second (websocket bytes), over the frames it read
    per_rx = doc["client_downlink_ws_bytes_per_s"]
    frame_bytes = int(per_rx / max(1.0, rf["frames_per_s"]["p50"]))
    row = {
        "fps_min": rf["frames_per_s"]["min"],
        "fps_p50": rf["frames_per_s"]["p50"],
        "gap_p50": rf["max_gap_ticks"]["p50"],
        "gap_max": rf["max_gap_ticks"]["max"],
        "mb_s": per_rx * rf["receivers"] / 1e6,
        "srv_cores": doc["server_cpu_cores"],
        "bots_cores": doc["bots_cpu_cores"],
    }
    return row, frame_bytes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--receivers", type=int, default=1000)
    ap.add_argument("--frame-bytes", type=int, default=None, help="default: mien's, measured")
    ap.add_argument("--upload-bytes", type=int, default=20)
    ap.add_argument("--readers", type=int, default=6, help="reader processes (the bots' 6)")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--no-mien", action="store_true", help="the floor alone (needs --frame-bytes)")
    a = ap.parse_args()
    if not 1 <= a.receivers <= 2000:
        ap.error("--receivers must be 1-2000")
    if not 1.0 <= a.seconds <= 60.0:
        ap.error("--seconds must be 1-60")
    if a.no_mien and a.frame_bytes is None:
        ap.error("--no-mien needs --frame-bytes")
    print(f"wire floor: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}", flush=True)
    rows = []
    fb = a.frame_bytes
    if not a.no_mien:
        print(f"  mien loadtest, {a.receivers} avatars, continuous ...", flush=True)
        m, measured = mien_row(a.receivers, a.seconds)
        fb = fb or measured
        rows.append((f"mien ({measured:,} B frames)", m))
    assert fb is not None
    print(f"  floor, {a.receivers} sockets, {fb:,}-byte frames at {TICK_HZ:.0f} Hz ...", flush=True)
    f = floor(a.receivers, fb, a.upload_bytes, a.readers, a.seconds)
    f["srv_cores"] = f["srv_user"] + f["srv_sys"]
    f["bots_cores"] = f["bots_user"] + f["bots_sys"]
    rows.append(("floor (kernel only)", f))
    print(
        f"\n  {'':<26} {'fps/rx min':>10} {'p50':>6} {'gap p50':>8} {'max':>6} "
        f"{'MB/s':>7} {'server cores':>13} {'bots cores':>11}"
    )
    for name, r in rows:
        extra = ""
        if "srv_sys" in r:
            extra = (
                f"   (server user {r['srv_user']:.2f} + sys {r['srv_sys']:.2f}; bots user "
                f"{r['bots_user']:.2f} + sys {r['bots_sys']:.2f}; frames skipped "
                f"{r['skipped_share'] * 100:.0f} %)"
            )
        print(
            f"  {name:<26} {r['fps_min']:>10.1f} {r['fps_p50']:>6.1f} {r['gap_p50']:>8.2f} "
            f"{r['gap_max']:>6.2f} {r['mb_s']:>7.1f} {r['srv_cores']:>13.2f} "
            f"{r['bots_cores']:>11.2f}{extra}"
        )
    need = a.receivers * fb * TICK_HZ / 1e6
    print(f"  full rate: {need:.0f} MB/s to {a.receivers} receivers ({TICK_HZ:.0f} frames/s each)")


if __name__ == "__main__":
    main()
