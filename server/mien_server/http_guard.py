"""The HTTP side's guards against slow and many connections (slowloris), and the one place
(besides ws.MienWebSocketProtocol) where mien relies on uvicorn's and asyncio's internals;
``guard_hook_problems`` names what moved after an upgrade (tests/server/test_http_guard.py
runs it, and ``uvicorn_options`` falls back to uvicorn's stock parts, with a warning, rather
than fail to start).

``MienHttpProtocol`` is uvicorn's h11 protocol plus:

- a deadline for each request head (``head_timeout_s``, from the connection, or from the
  end of the previous response on a kept-alive one): past it the socket is closed, with a
  408 when part of a head arrived;
- a deadline for each request body: ``body_timeout_s`` plus one second for every
  ``body_min_bytes_per_s`` bytes received so far, so an upload that keeps moving is never
  cut while a trickle (1 byte every 5 s) is dropped at ``body_timeout_s``; a 408 when no
  response has started;
- a cap on concurrent HTTP connections per peer address
  (``max_http_connections_per_client``, by default the websockets' own
  ``max_connections_per_client``): one more is answered 429 and closed at once. A
  connection counts while it is HTTP; once it becomes a websocket it leaves this count and
  the realtime side's (limits.ConnectionCounter) takes it over, so each socket is counted
  once. Peers in ``MIEN_TRUSTED_PROXIES`` are not capped here (a proxy carries many
  clients: cap them at the proxy).

``GuardedEventLoop`` is asyncio's selector loop with a sane accept loop: when accept()
fails for want of descriptors (EMFILE, ENFILE, ENOBUFS, ENOMEM) it stops accepting for
``ACCEPT_BACKOFF_S`` and logs one line per ``LOG_INTERVAL_S`` with a count. (CPython's
loop logs a traceback per failure and keeps trying up to ``backlog`` times per wake-up,
re-arming a retry for each: at ``ulimit -n 1024`` that wrote 196 MB of log in 10 s.) While
it backs off, new connections wait in the kernel's backlog, and are served as soon as the
deadlines above have freed descriptors.

Drops and refusals are counted (``HttpGuard.dropped``; on /metrics as
``mien_http_dropped_total{reason}``, with ``mien_http_accept_failures_total`` and
``mien_http_connections``) and logged rate-limited too, so an attack writes a few lines,
not one per socket."""

from __future__ import annotations

import asyncio
import errno
import inspect
import logging
import socket
import time
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import h11
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from uvicorn.protocols.http.h11_impl import H11Protocol

from .forwarded import TrustedProxies
from .settings import Settings

log = logging.getLogger("mien.http")

RESOURCE_ERRNOS = frozenset({errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM})
ACCEPT_BACKOFF_S = 0.25  # no accept() for this long after one failed for want of resources
LOG_INTERVAL_S = 10.0  # at most one line per this many seconds per kind of event


class RateLimitedLog:
    """One warning per ``interval_s`` for a recurring event, saying how many happened since
    the last line (the first is logged at once)."""

    def __init__(
        self,
        logger: logging.Logger,
        what: str,
        interval_s: float = LOG_INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.logger = logger
        self.what = what
        self.interval_s = interval_s
        self.clock = clock
        self.pending = 0  # events not yet in a line
        self.total = 0
        self.last = -1e18

    def event(self, detail: str = "") -> None:
        self.pending += 1
        self.total += 1
        now = self.clock()
        if now - self.last >= self.interval_s:
            since = (
                ""
                if self.last < -1e17
                else f" since the last such line {now - self.last:.0f} s ago"
            )
            self.logger.warning(
                "%s: %d time%s%s%s",
                self.what,
                self.pending,
                "" if self.pending == 1 else "s",
                since,
                f" (latest: {detail})" if detail else "",
            )
            self.pending = 0
            self.last = now


class HttpGuard:
    """One server's HTTP limits and counts (shared by all its HTTP connections)."""

    def __init__(self, settings: Settings) -> None:
        self.head_timeout_s = settings.head_timeout_s
        self.body_timeout_s = settings.body_timeout_s
        self.body_min_bytes_per_s = settings.body_min_bytes_per_s
        self.per_address = settings.http_connections_per_client()
        self.trusted = TrustedProxies.parse(settings.trusted_proxies)
        self.by_address: dict[str, int] = {}
        self.dropped: Counter[str] = Counter()  # reason -> connections dropped or refused
        self.logs = {
            "head_timeout": RateLimitedLog(
                log,
                f"closed HTTP connections whose request head took over {self.head_timeout_s:g} s",
            ),
            "body_timeout": RateLimitedLog(
                log,
                f"closed HTTP connections whose request body took over "
                f"{self.body_timeout_s:g} s (+1 s per {self.body_min_bytes_per_s:g} B)",
            ),
            "per_address": RateLimitedLog(
                log,
                f"refused HTTP connections over the per-address cap of {self.per_address} "
                "(MIEN_MAX_HTTP_CONNECTIONS_PER_CLIENT)",
            ),
        }

    def collect(self) -> Iterator[Metric]:
        """Prometheus (``attach`` registers the guard with the app's /metrics)."""
        dropped = CounterMetricFamily(
            "mien_http_dropped",
            "HTTP connections the guards closed or refused, by reason",
            labels=["reason"],
        )
        for reason in self.logs:
            dropped.add_metric([reason], float(self.dropped[reason]))
        yield dropped
        yield CounterMetricFamily(
            "mien_http_accept_failures",
            "accept() calls that failed for want of descriptors (then accepts pause)",
            value=float(GuardedEventLoop.accept_failures),
        )
        yield GaugeMetricFamily(
            "mien_http_connections",
            "HTTP connections open and counted per address (not yet websockets)",
            value=float(sum(self.by_address.values())),
        )

    def note(self, reason: str, detail: str = "") -> None:
        self.dropped[reason] += 1
        self.logs[reason].event(detail)

    def acquire(self, address: str) -> bool:
        n = self.by_address.get(address, 0)
        if n >= self.per_address:
            return False
        self.by_address[address] = n + 1
        return True

    def release(self, address: str) -> None:
        n = self.by_address.get(address, 0)
        if n <= 1:
            self.by_address.pop(address, None)
        else:
            self.by_address[address] = n - 1


def _plain_response(status: int, reason: str, text: str, extra: str = "") -> bytes:
    body = text.encode()
    return (
        f"HTTP/1.1 {status} {reason}\r\ncontent-type: text/plain; charset=utf-8\r\n"
        f"content-length: {len(body)}\r\nconnection: close\r\n{extra}\r\n"
    ).encode("latin-1") + body


HEAD = "head"
BODY = "body"


class MienHttpProtocol(H11Protocol):
    """uvicorn's h11 protocol with the head and body deadlines and the per-address cap
    (module docstring). ``guard`` is set per server by ``http_protocol``."""

    guard: HttpGuard
    _phase: str | None = None  # HEAD, BODY or None (the app has the whole request)
    _since = 0.0  # when the phase began
    _got = 0  # bytes received in this phase
    _timer: asyncio.TimerHandle | None = None
    _counted: str | None = None  # the address this connection counts against
    _upgraded = False  # became a websocket: nothing more to guard here

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        guard = self.guard
        host = self.client[0] if self.client else None
        if host is not None and host not in guard.trusted:
            if not guard.acquire(host):
                guard.note("per_address", host)
                transport.write(
                    _plain_response(
                        429,
                        "Too Many Requests",
                        f"too many connections from {host}: at most {guard.per_address} at "
                        "once (MIEN_MAX_HTTP_CONNECTIONS_PER_CLIENT)",
                        "retry-after: 1\r\n",
                    )
                )
                transport.close()
                return
            self._counted = host
        self._track()

    def connection_lost(self, exc: Exception | None) -> None:
        self._stop()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        self._got += len(data)
        super().data_received(data)
        self._track()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        self._track()

    def handle_websocket_upgrade(self, event: h11.Request) -> None:
        self._upgraded = True
        self._stop()  # from here the websocket protocol (and its limits) has the socket
        super().handle_websocket_upgrade(event)

    def _stop(self) -> None:
        self._phase = None
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._counted is not None:
            self.guard.release(self._counted)
            self._counted = None

    def _track(self) -> None:
        """Start the deadline of the phase the request is in now, if it changed."""
        transport = self.transport
        if self._upgraded or transport is None or transport.is_closing():
            return
        state = self.conn.their_state
        phase = HEAD if state is h11.IDLE else BODY if state is h11.SEND_BODY else None
        if phase == self._phase:
            return
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._phase = phase
        self._since = time.monotonic()
        self._got = 0
        if phase == HEAD:
            self._timer = self.loop.call_later(self.guard.head_timeout_s, self._expired)
        elif phase == BODY:
            self._timer = self.loop.call_later(self.guard.body_timeout_s, self._expired)

    def _expired(self) -> None:
        self._timer = None
        transport = self.transport
        if transport.is_closing():
            return
        guard = self.guard
        host = self.client[0] if self.client else "?"
        if self._phase == BODY:
            allowed = self._since + guard.body_timeout_s + self._got / guard.body_min_bytes_per_s
            left = allowed - time.monotonic()
            if left > 0:  # still moving fast enough: look again when this much is used up
                self._timer = self.loop.call_later(left, self._expired)
                return
            guard.note("body_timeout", host)
            cycle = self.cycle
            if cycle is not None and not cycle.response_started:
                text = (
                    f"the request body did not arrive in time ({guard.body_timeout_s:g} s, "
                    f"plus 1 s per {guard.body_min_bytes_per_s:g} bytes received)"
                )
                transport.write(_plain_response(408, "Request Timeout", text))
                if self.access_log:
                    scope = cycle.scope
                    self.access_logger.info(
                        '%s - "%s %s HTTP/%s" %d',
                        host,
                        scope["method"],
                        scope["path"],
                        scope["http_version"],
                        408,
                    )
            if cycle is not None:
                # the app's receive() answers http.disconnect; its response goes nowhere
                cycle.disconnected = True
                cycle.message_event.set()
        elif self._phase == HEAD:
            guard.note("head_timeout", host)
            if self._got:  # part of a head came: say why, then close
                text = f"the request head did not arrive within {guard.head_timeout_s:g} s"
                transport.write(_plain_response(408, "Request Timeout", text))
        else:
            return
        self._phase = None
        transport.close()


def http_protocol(settings: Settings) -> tuple[type[MienHttpProtocol], HttpGuard]:
    """``MienHttpProtocol`` bound to one new ``HttpGuard`` for this server's settings."""
    guard = HttpGuard(settings)
    proto = type("MienHttpProtocol", (MienHttpProtocol,), {"guard": guard})
    return proto, guard


# -- the accept loop ----------------------------------------------------------------------

_accept_log = RateLimitedLog(log, "accept() failed for want of descriptors; pausing accepts")


class _Accepting:
    """The listening socket as the loop's accept loop sees it: a resource error ends that
    loop (as an empty backlog does) and is remembered, so the loop can back off."""

    __slots__ = ("error", "sock")

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.error: OSError | None = None

    def accept(self) -> tuple[socket.socket, Any]:
        try:
            return self.sock.accept()
        except OSError as exc:
            if exc.errno in RESOURCE_ERRNOS:
                self.error = exc
                raise BlockingIOError(exc.errno, exc.strerror) from exc
            raise

    def fileno(self) -> int:
        return self.sock.fileno()


class GuardedEventLoop(asyncio.SelectorEventLoop):
    """asyncio's selector loop whose accept loop backs off, quietly, when out of
    descriptors (module docstring). Overrides the private ``_accept_connection``; its
    parameters are checked by ``guard_hook_problems``."""

    accept_failures = 0

    def _accept_connection(  # type: ignore[override]
        self,
        protocol_factory: Callable[[], asyncio.BaseProtocol],
        sock: socket.socket,
        *args: Any,
        **kwargs: Any,
    ) -> None:
        accepting = _Accepting(sock)
        super()._accept_connection(protocol_factory, accepting, *args, **kwargs)  # type: ignore[misc]
        exc = accepting.error
        if exc is None:
            return
        GuardedEventLoop.accept_failures += 1
        _accept_log.event(f"[Errno {exc.errno}] {exc.strerror}; retrying in {ACCEPT_BACKOFF_S:g} s")
        self._remove_reader(sock.fileno())  # type: ignore[attr-defined]
        self.call_later(
            ACCEPT_BACKOFF_S,
            self._resume_accepting,
            protocol_factory,
            sock,
            args,
            kwargs,
        )

    def _resume_accepting(
        self,
        protocol_factory: Callable[[], asyncio.BaseProtocol],
        sock: socket.socket,
        args: tuple[Any, ...],
        kwargs: dict[str, Any],
    ) -> None:
        if sock.fileno() == -1:  # the server closed meanwhile
            return
        self._start_serving(protocol_factory, sock, *args, **kwargs)  # type: ignore[attr-defined]


def guarded_event_loop() -> asyncio.AbstractEventLoop:
    """The loop factory ``uvicorn_options`` names (uvicorn's ``loop=`` import string)."""
    return GuardedEventLoop()


# -- uvicorn options and the startup check --------------------------------------------------


def _module_text(obj: Any) -> str:
    """The source of the module that defines ``obj``, read as text. (Not
    ``inspect.getsource``: for a class it parses the module with ``ast``, which on CPython
    3.11.7 can fail with "AST constructor recursion depth mismatch" when the interpreter's
    recursion bookkeeping is off — seen under pytest-xdist.)"""
    path = inspect.getsourcefile(obj)
    if path is None:
        raise OSError(f"no source file for {obj!r}")
    with open(path, encoding="utf-8") as f:
        return f.read()


def guard_hook_problems() -> list[str]:
    """What the guards need of uvicorn's h11 protocol and of asyncio's selector loop and do
    not find; empty when all is there."""
    problems: list[str] = []
    for name in (
        "connection_made",
        "connection_lost",
        "data_received",
        "on_response_complete",
        "handle_websocket_upgrade",
    ):
        if not callable(getattr(H11Protocol, name, None)):
            problems.append(f"H11Protocol.{name} is gone")
    src = _module_text(H11Protocol)
    for needle in ("self.conn", "self.cycle", "self.client", "self.loop", "self.access_log"):
        if needle not in src:
            problems.append(f"H11Protocol no longer keeps {needle}")
    try:
        cycle_src = _module_text(
            __import__("uvicorn.protocols.http.h11_impl", fromlist=["x"]).RequestResponseCycle
        )
    except (OSError, AttributeError, TypeError):
        cycle_src = ""
    for needle in ("self.disconnected", "self.message_event", "self.response_started"):
        if needle not in cycle_src:
            problems.append(f"RequestResponseCycle no longer keeps {needle}")
    base = asyncio.SelectorEventLoop
    for name in ("_accept_connection", "_start_serving", "_remove_reader"):
        if not callable(getattr(base, name, None)):
            problems.append(f"asyncio.SelectorEventLoop.{name} is gone")
    if not problems:
        accept = list(inspect.signature(base._accept_connection).parameters)  # type: ignore[attr-defined]
        start = list(inspect.signature(base._start_serving).parameters)  # type: ignore[attr-defined]
        if accept[:3] != ["self", "protocol_factory", "sock"] or accept != start:
            problems.append(
                "asyncio's _accept_connection/_start_serving parameters changed: "
                f"{accept} / {start}"
            )
        if "sock.accept()" not in inspect.getsource(base._accept_connection):  # type: ignore[attr-defined]
            problems.append("asyncio's _accept_connection no longer calls sock.accept()")
    return problems


def attach(app: Any, options: dict[str, Any]) -> HttpGuard | None:
    """Put the guard that ``options`` (``uvicorn_options``) carries on ``app``: as
    ``app.state.http_guard``, and its counts on the app's /metrics (the realtime side's
    registry). None when the guards are off."""
    guard = getattr(options.get("http"), "guard", None)
    if not isinstance(guard, HttpGuard):
        return None
    app.state.http_guard = guard
    rt = getattr(app.state, "realtime", None)
    if rt is not None:
        rt.metrics.registry.register(guard)
    return guard


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """What ``mien serve`` passes uvicorn for the HTTP side: the guarded h11 protocol and
    loop, and no uvicorn proxy-header handling (forwarded.ForwardedHeaders does it, for
    ``MIEN_TRUSTED_PROXIES`` only; uvicorn's trusts 127.0.0.1 by default)."""
    options: dict[str, Any] = {
        "proxy_headers": False,
        "forwarded_allow_ips": str(TrustedProxies.parse(settings.trusted_proxies)),
    }
    problems = guard_hook_problems()
    if problems:
        log.warning(
            "HTTP deadlines and the per-address cap are off (uvicorn or asyncio changed: %s)",
            "; ".join(problems),
        )
        options["loop"] = "asyncio"  # not uvicorn's "auto", which would take uvloop
        return options
    proto, _guard = http_protocol(settings)
    options["http"] = proto
    options["loop"] = f"{__name__}:guarded_event_loop"
    return options
