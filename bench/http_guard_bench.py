"""What the HTTP guards (server/mien_server/http_guard.py) cost and what they buy, beside
uvicorn's stock h11 protocol serving the same app, in the same run:

1. keep-alive ``GET /healthz`` requests a second from one client (the guards' per-request
   work: a deadline timer per phase, the per-address count);
2. slowloris: ``--heads`` sockets that open and send half a request head; how many the
   server still holds ``--hold`` seconds later (head deadline ``--head-timeout``), and
   /healthz's latency from another address meanwhile.

Both servers are ``mien serve``-equivalent child processes on 127.0.0.1 (the peer: the
same ``create_app`` under ``uvicorn.Config(http="h11", loop="asyncio")``).

    .venv/bin/python bench/http_guard_bench.py [--seconds 2] [--rounds 5] [--heads 1000] [--hold 12]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import selectors
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator

import httpx

SECRET = "http-guard-bench-secret-0123456789abcdef"

PEER = """
import sys, uvicorn
from mien_server.app import create_app
from mien_server.settings import Settings
s = Settings(host="127.0.0.1", port=int(sys.argv[1]), data_dir=sys.argv[2])
uvicorn.run(create_app(s), host=s.host, port=s.port, http="h11", loop="asyncio",
            log_level="warning", lifespan="on")
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def server(kind: str, head_timeout: float) -> Iterator[int]:
    port = free_port()
    data = tempfile.mkdtemp(prefix=f"mien-bench-{kind}-")
    env = {
        **os.environ,
        "MIEN_SECRET": SECRET,
        "MIEN_HEAD_TIMEOUT_S": str(head_timeout),
        "MIEN_MAX_HTTP_CONNECTIONS_PER_CLIENT": "100000",  # the deadline, not the cap
    }
    if kind == "mien":
        cmd = [sys.executable, "-m", "mien_cli", "serve", "--port", str(port), "--data", data]
    else:
        cmd = [sys.executable, "-c", PEER, str(port), data]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                    break
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{kind} server did not start")
            time.sleep(0.1)
        yield port
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def requests_per_s(port: int, seconds: float) -> float:
    with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as c:
        c.get("/healthz")
        n = 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            c.get("/healthz")
            n += 1
        return n / (time.perf_counter() - start)


def healthz_ms(port: int, n: int = 5) -> float:
    times = []
    transport = httpx.HTTPTransport(local_address="127.0.0.2")
    with httpx.Client(transport=transport, timeout=30) as c:
        for _ in range(n):
            t = time.perf_counter()
            c.get(f"http://127.0.0.1:{port}/healthz", headers={"Connection": "close"})
            times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times)


def slowloris(port: int, heads: int, hold: float) -> tuple[int, float]:
    """(sockets still held after ``hold`` s, /healthz median ms while they are open)."""
    socks = []
    for _ in range(heads):
        s = socket.create_connection(("127.0.0.1", port), timeout=10)
        s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        socks.append(s)
    ms = healthz_ms(port)
    sel = selectors.DefaultSelector()
    for s in socks:
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
    open_ = set(socks)
    until = time.monotonic() + hold
    while time.monotonic() < until:
        for key, _ in sel.select(0.2):
            s = key.fileobj
            assert isinstance(s, socket.socket)
            try:
                data = s.recv(65536)
            except OSError:
                data = b""
            if not data:
                sel.unregister(s)
                open_.discard(s)
    sel.close()
    for s in socks:
        s.close()
    return len(open_), ms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="per throughput run")
    ap.add_argument("--rounds", type=int, default=5, help="throughput runs per server")
    ap.add_argument("--heads", type=int, default=1000, help="slowloris sockets")
    ap.add_argument("--hold", type=float, default=12.0, help="seconds to watch them")
    ap.add_argument("--head-timeout", type=float, default=10.0)
    args = ap.parse_args()
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = args.heads * 2 + 256
    if soft < want:
        resource.setrlimit(resource.RLIMIT_NOFILE, (min(want, hard), hard))
    kinds = ("mien", "peer")
    rps: dict[str, list[float]] = {k: [] for k in kinds}
    rows = []
    with server("mien", args.head_timeout) as a, server("peer", args.head_timeout) as b:
        ports = {"mien": a, "peer": b}
        for _ in range(args.rounds):  # interleaved, so both see the same machine
            for kind in kinds:
                rps[kind].append(requests_per_s(ports[kind], args.seconds))
        for kind in kinds:
            held, ms = slowloris(ports[kind], args.heads, args.hold)
            rows.append((kind, held, ms))
    name = {"mien": "mien (guarded h11)", "peer": "uvicorn stock h11"}
    print(
        f"{'server':<20} {'req/s keep-alive (median, best)':>32} "
        f"{f'held after {args.hold:g} s':>18} {'healthz ms meanwhile':>21}"
    )
    for kind, held, ms in rows:
        r = rps[kind]
        cell = f"{statistics.median(r):.0f}, {max(r):.0f}"
        print(f"{name[kind]:<20} {cell:>32} {f'{held}/{args.heads}':>18} {ms:>21.1f}")
    print(f"(head deadline {args.head_timeout:g} s; load average {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
