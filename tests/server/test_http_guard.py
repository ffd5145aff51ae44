"""Slowloris and descriptor exhaustion against a real ``mien serve`` (issue 14, finding 2),
over real sockets on 127.0.0.1 with short deadlines set by MIEN_* variables: unfinished
request heads and trickling bodies are dropped at their deadlines, one address cannot
hold more than its share of HTTP connections, and at ``ulimit -n 1024`` a flood of
sockets neither stops /healthz from answering another address nor fills the log."""

from __future__ import annotations

import contextlib
import resource
import selectors
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from serve_process import ServeProcess

from mien_server.commands import uvicorn_config
from mien_server.http_guard import (
    GuardedEventLoop,
    MienHttpProtocol,
    RateLimitedLog,
    guard_hook_problems,
)
from mien_server.settings import Settings

SECRET = "http-guard-tests-secret-0123456789abcdef"
HEAD_S = 1.5  # the servers' head deadline in these tests
BODY_S = 2.0  # and body deadline


def _raise_nofile(n: int) -> None:
    """This test process holds a thousand sockets or more: lift its own soft limit."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = n if hard == resource.RLIM_INFINITY else min(n, hard)
    if soft < want:
        resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
    assert resource.getrlimit(resource.RLIMIT_NOFILE)[0] >= min(n, 4000), "cannot open sockets"


@contextlib.contextmanager
def mien_serve(tmp: Path, nofile: int | None = None, **env: str) -> Iterator[ServeProcess]:
    """``mien serve`` in a child process (optionally under ``ulimit -n nofile``)."""

    def limit() -> None:
        if nofile is not None:
            resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))

    settings = {"secret": SECRET, **env}
    srv = ServeProcess.spawn(tmp, tmp / "serve.log", settings=settings, preexec_fn=limit)
    try:
        srv.wait_ready(60.0)
        yield srv
    finally:
        srv.stop()


def open_sockets(port: int, n: int, source: str = "127.0.0.1") -> list[socket.socket]:
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.bind((source, 0))
        s.settimeout(5)
        s.connect(("127.0.0.1", port))
        socks.append(s)
    return socks


def wait_closed(
    socks: list[socket.socket], timeout: float, start: float | None = None
) -> tuple[dict[socket.socket, float], dict[socket.socket, bytes]]:
    """When each socket was closed by the server (EOF or reset), in seconds after
    ``start`` (default: now), and what it had sent; waits at most ``timeout``."""
    start = time.monotonic() if start is None else start
    closed: dict[socket.socket, float] = {}
    got: dict[socket.socket, bytes] = {s: b"" for s in socks}
    sel = selectors.DefaultSelector()
    for s in socks:
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
    try:
        until = time.monotonic() + timeout
        while len(closed) < len(socks) and time.monotonic() < until:
            for key, _ in sel.select(0.2):
                s = key.fileobj
                assert isinstance(s, socket.socket)
                try:
                    data = s.recv(65536)
                except (ConnectionResetError, BrokenPipeError):
                    data = b""
                except BlockingIOError:
                    continue
                if data:
                    got[s] += data
                    continue
                closed[s] = time.monotonic() - start
                sel.unregister(s)
    finally:
        sel.close()
    return closed, got


def healthz_from(port: int, source: str, timeout: float) -> float:
    """Seconds until GET /healthz from ``source`` answers 200."""
    start = time.monotonic()
    transport = httpx.HTTPTransport(local_address=source)
    with httpx.Client(transport=transport, timeout=timeout) as c:
        r = c.get(f"http://127.0.0.1:{port}/healthz")
    assert r.status_code == 200, r.text
    return time.monotonic() - start


def metric(srv: ServeProcess, name: str) -> float:
    """One sample from the server's /metrics, e.g. 'mien_http_dropped_total{reason="x"}'."""
    text = httpx.get(srv.url + "/metrics", timeout=10).text
    for line in text.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[-1])
    raise AssertionError(f"{name} not in /metrics:\n{text[:2000]}")


def close_all(socks: list[socket.socket]) -> None:
    for s in socks:
        s.close()


# -- the hooks -----------------------------------------------------------------------------


def test_mien_serve_runs_the_guarded_protocol_and_loop(tmp_path: Path) -> None:
    assert guard_hook_problems() == []
    cfg = uvicorn_config(Settings(host="127.0.0.1", port=0, data_dir=tmp_path, secret=SECRET))
    assert issubclass(cfg.http, MienHttpProtocol)  # type: ignore[arg-type]
    factory = cfg.get_loop_factory()
    assert factory is not None
    loop = factory()
    try:
        assert isinstance(loop, GuardedEventLoop)
    finally:
        loop.close()
    assert cfg.proxy_headers is False  # forwarded.ForwardedHeaders decides


def test_rate_limited_log_says_how_many() -> None:
    import logging

    now = [0.0]
    lines: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append(record.getMessage())

    logger = logging.getLogger("mien.test.ratelimited")
    logger.addHandler(Keep())
    logger.propagate = False
    rl = RateLimitedLog(logger, "accept() failed", interval_s=5.0, clock=lambda: now[0])
    for i in range(10_000):
        now[0] = i * 0.001  # 10,000 failures in 10 s
        rl.event("EMFILE")
    assert len(lines) == 2 and rl.total == 10_000
    assert lines[0].startswith("accept() failed: 1 time")
    assert "accept() failed: 5000 times since the last such line 5 s ago" in lines[1]


# -- slowloris ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    _raise_nofile(8192)
    with mien_serve(
        tmp_path_factory.mktemp("guarded"),
        HEAD_TIMEOUT_S=str(HEAD_S),
        BODY_TIMEOUT_S=str(BODY_S),
        MAX_HTTP_CONNECTIONS_PER_CLIENT="5000",  # the deadlines, not the cap, drop these
    ) as srv:
        yield srv


def test_a_thousand_unfinished_heads_are_dropped_at_the_deadline(guarded: ServeProcess) -> None:
    opened = time.monotonic()
    socks = open_sockets(guarded.port, 1000)
    try:
        partial = socks[:500]
        for s in partial:  # a head that never ends; the other 500 send nothing
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        # held meanwhile, the server still answers
        assert healthz_from(guarded.port, "127.0.0.2", 5) < 2
        closed, got = wait_closed(socks, HEAD_S + 8, start=opened)
        assert len(closed) == 1000, f"{1000 - len(closed)} sockets still held"
        assert min(closed.values()) > HEAD_S * 0.9, "dropped before the deadline"
        for s in partial:
            assert got[s].startswith(b"HTTP/1.1 408 "), got[s][:80]
            assert b"request head did not arrive within 1.5 s" in got[s]
        assert all(got[s] == b"" for s in socks[500:])  # nothing asked: closed quietly
    finally:
        close_all(socks)
    assert healthz_from(guarded.port, "127.0.0.1", 5) < 2
    assert metric(guarded, 'mien_http_dropped_total{reason="head_timeout"}') >= 1000
    text = guarded.text(None)
    assert "request head took over 1.5 s" in text
    assert text.count("request head took over") <= 3  # rate-limited, with a count


def test_fifty_trickling_posts_are_dropped(guarded: ServeProcess) -> None:
    head = (
        b"POST /api/rooms HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: application/json\r\n"
        b"content-length: 1000\r\n\r\n{"
    )
    socks = open_sockets(guarded.port, 50)
    try:
        for s in socks:
            s.sendall(head)
        start = time.monotonic()
        open_ = list(socks)
        while time.monotonic() - start < BODY_S + 1:  # 1 byte each every 0.5 s
            for s in list(open_):
                try:
                    s.sendall(b" ")
                except OSError:
                    open_.remove(s)
            time.sleep(0.5)
        closed, got = wait_closed(socks, 8)
        assert len(closed) == 50, f"{50 - len(closed)} trickling POSTs still held"
        for s in socks:
            assert got[s].startswith(b"HTTP/1.1 408 "), got[s][:80]
            assert b"request body did not arrive in time" in got[s]
    finally:
        close_all(socks)
    assert metric(guarded, 'mien_http_dropped_total{reason="body_timeout"}') >= 50
    text = guarded.text(None)
    assert "Traceback" not in text and "Exception in ASGI" not in text
    assert '"POST /api/rooms HTTP/1.1" 408' in text  # the access log says what happened


def test_an_upload_that_keeps_moving_is_not_cut(guarded: ServeProcess) -> None:
    # 160 kB at ~64 kB/s takes longer than the 2 s body deadline, but each 32 KiB received
    # buys a second: the request reaches the app (which refuses the over-long name, 422)
    body = b'{"name": "' + b"x" * 160_000 + b'"}'
    s = open_sockets(guarded.port, 1)[0]
    try:
        s.sendall(
            b"POST /api/rooms HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: application/json\r\n"
            + f"content-length: {len(body)}\r\nconnection: close\r\n\r\n".encode()
        )
        start = time.monotonic()
        for i in range(0, len(body), 8000):
            s.sendall(body[i : i + 8000])
            time.sleep(0.125)
        assert time.monotonic() - start > BODY_S
        _, got = wait_closed([s], 10)
        status = got[s].split(b"\r\n", 1)[0]
        assert status.startswith(b"HTTP/1.1 4") and b" 408 " not in status, status
    finally:
        s.close()


# -- ulimit -n 1024 -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def low_ulimit(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    _raise_nofile(8192)
    with mien_serve(
        tmp_path_factory.mktemp("ulimit"), nofile=1024, HEAD_TIMEOUT_S=str(HEAD_S)
    ) as srv:
        yield srv


def test_ulimit_1024_and_1100_sockets_from_one_address(low_ulimit: ServeProcess) -> None:
    log_before = low_ulimit.log_bytes()
    socks = open_sockets(low_ulimit.port, 1100, source="127.0.0.3")
    try:
        # while they are open another address is served at once
        assert healthz_from(low_ulimit.port, "127.0.0.2", 5) < 1.5
        closed, got = wait_closed(socks, HEAD_S + 8)
        assert len(closed) == 1100
        # the per-address cap (64, like websockets') holds: the rest were refused (429),
        # the 64 held closed quietly at the head deadline
        refused = [s for s in socks if got[s].startswith(b"HTTP/1.1 429 ")]
        assert len(refused) >= 1100 - 64, len(refused)
        assert b"too many connections from 127.0.0.3: at most 64" in got[refused[0]]
        assert sum(1 for s in socks if got[s] == b"") <= 64
        assert metric(low_ulimit, 'mien_http_dropped_total{reason="per_address"}') >= 1036
    finally:
        close_all(socks)
    grown = low_ulimit.log_bytes() - log_before
    assert grown < 4000, low_ulimit.text()


def test_ulimit_1024_out_of_descriptors(low_ulimit: ServeProcess) -> None:
    # 1100 sockets from 20 addresses (55 each, under the cap): past 1024 descriptors the
    # server cannot accept; it backs off, logs a line with a count, and /healthz from
    # another address is answered once the head deadline has freed descriptors
    log_before = low_ulimit.log_bytes()
    socks: list[socket.socket] = []
    try:
        for i in range(20):
            socks += open_sockets(low_ulimit.port, 55, source=f"127.0.0.{10 + i}")
        time.sleep(0.5)
        took = healthz_from(low_ulimit.port, "127.0.0.2", HEAD_S + 8)
        assert took < HEAD_S + 6
        closed, _ = wait_closed(socks, HEAD_S + 8)
        assert len(closed) == 1100
    finally:
        close_all(socks)
    assert healthz_from(low_ulimit.port, "127.0.0.2", 5) < 1.5
    assert metric(low_ulimit, "mien_http_accept_failures_total") >= 1
    text = low_ulimit.text(None)
    assert "accept() failed for want of descriptors" in text, text[-3000:]
    assert "Too many open files" in text
    assert text.count("accept() failed") <= 3
    assert "Traceback" not in text
    grown = low_ulimit.log_bytes() - log_before
    assert grown < 4000, text[-4000:]
