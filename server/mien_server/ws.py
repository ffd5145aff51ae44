"""The websocket shell's byte side: ``Connection`` is the write side the rooms use, with
the one question latest-state-wins needs answered without blocking: can this socket take a
frame right now? ``websocket_protocol`` builds the uvicorn protocol that exposes the
transport for that (and sets TCP_USER_TIMEOUT and a bounded send buffer on the socket);
``uvicorn_options`` is what ``mien serve`` passes to uvicorn. (The ASGI endpoint, which
admits and joins, is ``realtime.WsEndpoint``.)

The hot path skips ASGI both ways: once a connection has joined, its small binary frames
are unmasked in ``data_received`` and handed to the session synchronously (no queue, no
task switch, no pause/resume of reading per message), and frames go out pre-framed
(``framing``) with one ``transport.write``. Every other frame (text, control, fragmented,
oversized) still goes, whole, through websockets' parser and uvicorn's ASGI queue.

Why mien owns framing, and what it costs: a room frame is encoded once and framed once,
and those same bytes are written to every member (the websockets library would frame it
again per member, and an ASGI send is a task hop per member per frame). That needs two
things uvicorn does not offer publicly, both kept in ``MienWebSocketProtocol`` and checked
by ``uvicorn_hook_problems`` (tests/server/test_ws_uvicorn_hook.py): the protocol's
transport (to write and to see its buffer) and its ASGI receive queue (to hand a refusal
from the fast path to the endpoint, and to know nothing earlier is still queued). Tested
with uvicorn 0.56 (websockets 17)."""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import logging
import socket
import time
from collections.abc import Callable
from typing import Any

from starlette.types import Message, Send
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from mien_protocol.errors import ProtocolError

from . import framing, http_guard
from .errors import MienError, Refusal, refusal
from .framing import Payload, apply_mask
from .settings import Settings

log = logging.getLogger("mien.realtime")
UVICORN_TESTED = ("0.56", "0.57")  # uvicorn versions the protocol hook below is tested with

# frame bytes the fast path compares against (framing's names, bound here once)
BINARY_MESSAGE = framing.BINARY_MESSAGE
PONG_FRAME = framing.PONG_FRAME
LENGTH = framing.LENGTH
LENGTH_16 = framing.LENGTH_16
MASKED = framing.MASKED
HEAD = 2 + framing.MASK_BYTES  # a masked frame's head with a 7-bit length: 2 bytes + mask
MESSAGE_OPCODES = (framing.Opcode.TEXT, framing.Opcode.BINARY)

PROTOCOL_KEY = "mien.protocol"  # scope["extensions"] key set by websocket_protocol()
REFUSAL = "mien.refusal"  # an ASGI-queue event: the fast path refused the connection
SEND_BUFFER_BYTES = 64 * 1024  # SO_SNDBUF per websocket (the kernel doubles it)
# SO_RCVBUF per websocket: clients send small updates, and a flooder's read chunk (parsed
# in one go by uvicorn, blocking the loop) stays a few milliseconds of work
RECEIVE_BUFFER_BYTES = 8 * 1024
AFTER_CLOSE_BYTES = 16 * 1024  # what a peer may still send after our close frame
# Read probes: a websocket Ping (payload PROBE_TAG + u16) written after a frame (in the
# frame's own transport.write, so the probe costs no system call of its own), at most one
# outstanding per member, once PROBE_BYTES have gone out since the last one and at most
# every probe interval. Every websocket client answers a Ping in stream order when it
# reads it, so the Pong says the member has read everything written before it. A member
# whose probe is unanswered for longer than its round trip (the least seen lately) plus
# its lag limit is not up to date: kernel buffers (ours and the client's) hold the frames
# it has not read, and more would only queue behind them, so it is skipped and later gets
# one Snapshot (latest state wins).
PROBE_TAG = b"mien"
PROBE_PAYLOAD = len(PROBE_TAG) + 2  # the tag and a u16 number
PROBE_PONG = MASKED | PROBE_PAYLOAD  # second byte of a client's Pong to a read probe
PROBE_BYTES = 2048  # big frames: a probe about every tick (probe_every)
RTT_WEIGHT = 0.125  # the EWMA weight of the newest probe in ``Connection.rtt`` (TCP's)
PROBE_IDLE_S = 0.5  # small frames: still a probe this often (12 B/s down, 12 up)


class Connection:
    """One accepted websocket, as the rooms see it. ``writable`` is True when the
    transport's buffer is empty: then a write completes without waiting, so a flush can
    write to every member in one pass and skip (never queue for) the ones that are full.
    ``send`` is synchronous on mien's protocol (pre-framed bytes straight to the
    transport); on uvicorn's stock protocol it goes through an ASGI send task."""

    __slots__ = (
        "_busy",
        "_send",
        "address",
        "blocked_since",
        "closed",
        "lag_limit",
        "min_rtt",
        "probe_at",
        "probe_every",
        "probe_n",
        "probe_sent",
        "proto",
        "rtt",
        "transport",
        "unprobed",
    )

    def __init__(
        self,
        send: Send,
        proto: MienWebSocketProtocol | None,
        address: str,
        *,
        lag_limit: float = 0.75 / 30,  # the settings' defaults: 0.75 of a 30 Hz tick
        probe_every: float = 1 / 30,
    ) -> None:
        self._send = send
        self.proto = proto  # MienWebSocketProtocol, or None on uvicorn's stock protocol
        self.transport: asyncio.WriteTransport | None = None if proto is None else proto.transport
        self.address = address
        self.closed = False
        self._busy = False  # only without a transport: a write task is in flight
        self.blocked_since: float | None = None  # when its buffer was first seen non-empty
        # read probes (see PROBE_TAG): the outstanding one's send time, or None
        self.lag_limit = lag_limit
        self.probe_every = probe_every
        self.probe_sent: float | None = None
        self.probe_at = -1e9  # when the last probe went out
        self.probe_n = 0
        self.min_rtt = 0.0  # the least round trip lately: the network's share of a wait
        self.rtt = -1.0  # the round trip, smoothed (EWMA of the probes); -1: none answered yet
        self.unprobed = 0  # bytes written since the last probe
        if proto is not None:
            proto.on_probe = self._answered

    def buffered(self) -> int:
        if self.transport is not None:
            return self.transport.get_write_buffer_size()
        return 1 if self._busy else 0

    def writable(self) -> bool:
        """The transport's buffer is empty and the member has read what it was sent
        (no read probe unanswered past ``lag_limit``)."""
        if self.closed:
            return False
        t = self.transport
        if t is None:
            return not self._busy
        # ``lagging`` inlined: asked for every member of every frame
        sent = self.probe_sent
        if sent is not None and time.monotonic() - sent > self.min_rtt + self.lag_limit:
            return False
        return t.get_write_buffer_size() == 0 and not t.is_closing()

    def lagging(self) -> bool:
        """Its read probe has waited longer than the round trip plus the lag limit."""
        sent = self.probe_sent
        return sent is not None and time.monotonic() - sent > self.min_rtt + self.lag_limit

    def _due_probe(self, n: int) -> bytes:
        """After ``n`` more bytes: the read probe (a Ping) to write with them when one is
        due, else b"". The caller writes it in the same ``transport.write`` as the frame
        it follows: one ``send()`` for both, not two."""
        self.unprobed += n
        if self.probe_sent is not None or self.transport is None:
            return b""
        now = time.monotonic()
        since = now - self.probe_at
        if (self.unprobed >= PROBE_BYTES and since >= self.probe_every) or since >= PROBE_IDLE_S:
            self.probe_n = (self.probe_n + 1) & 0xFFFF
            self.probe_sent = self.probe_at = now
            self.unprobed = 0
            return framing.ping(PROBE_TAG + self.probe_n.to_bytes(2, "little"))
        return b""

    def _answered(self, n: int) -> None:
        if n == self.probe_n and self.probe_sent is not None:
            rtt = time.monotonic() - self.probe_sent
            self.probe_sent = None
            # the least round trip, allowed to rise slowly (doubles in ~700 probes) so a
            # path that got longer is learnt; the first answer sets it
            self.min_rtt = rtt if self.probe_n == 1 else min(rtt, self.min_rtt * 1.001 + 1e-5)
            # what a member reports as this link's latency (v4 Latency): a probe waits
            # behind the frames before it, so one slow read is smoothed, not shown
            self.rtt = rtt if self.rtt < 0 else self.rtt + RTT_WEIGHT * (rtt - self.rtt)

    def send(
        self, payloads: list[Payload], frame: Callable[[Payload], bytes] = framing.message
    ) -> int:
        """Write whole messages (in order); returns the payload bytes written. ``frame``:
        the room runtime's cache, so a payload every member gets is framed once."""
        t = self.transport
        proto = self.proto
        if t is None or proto is None:
            self._busy = True
            task = asyncio.get_running_loop().create_task(self._write(payloads))
            task.add_done_callback(self._done)
            return sum(len(p) for p in payloads)
        n = 0
        out: list[bytes] = []
        for p in payloads:
            if self.closed or t.is_closing() or proto.close_sent:
                self.closed = True
                break
            out.append(frame(p))
            n += len(p)
        if out:  # the messages and a due probe in one write (one send() for all)
            probe = self._due_probe(n)
            if probe:
                out.append(probe)
            t.write(out[0] if len(out) == 1 else b"".join(out))
        return n

    async def send_wait(self, payloads: list[Payload]) -> int:
        """``send``, but on the stock protocol it returns once the messages are out."""
        if self.transport is None:
            return await self._write(payloads)
        return self.send(payloads)

    def send_framed(self, framed: bytes) -> None:
        """Write one message already framed (``framing.message``; the caller checked
        writable)."""
        t = self.transport
        assert t is not None
        if self.probe_sent is None:
            probe = self._due_probe(len(framed))
            t.write(framed + probe if probe else framed)
        else:  # a probe is out: no other can be due, just count (``_due_probe`` inlined)
            self.unprobed += len(framed)
            t.write(framed)

    def _done(self, task: asyncio.Task[int]) -> None:
        self._busy = False

    async def _write(self, payloads: list[Payload]) -> int:
        n = 0
        for p in payloads:
            msg: Message = (
                {"type": "websocket.send", "bytes": p}
                if isinstance(p, bytes)
                else {"type": "websocket.send", "text": p}
            )
            try:
                await self._send(msg)
            except Exception:  # the peer is gone; the receive loop sees the disconnect
                self.closed = True
                return n
            n += len(p)
        return n

    def install(self, sink: Callable[[bytes], None]) -> bool:
        """Route this connection's binary messages to ``sink`` straight from the
        protocol, once nothing earlier is still queued for the ASGI loop (so order holds).
        False when that cannot be done now (stock protocol, or messages queued)."""
        return self.proto is not None and self.proto.install(sink)

    async def close(self, code: int, reason: str, *, hard: bool = False) -> None:
        """Send a close frame. ``hard``: also close the socket once the frame is out,
        without waiting for the peer's reply (a flooder would keep us parsing meanwhile)."""
        if self.closed and (self.proto is None or self.proto.close_sent):
            return
        self.closed = True
        if self.proto is not None:
            self.proto.sink = None
        with contextlib.suppress(Exception):
            await self._send({"type": "websocket.close", "code": code, "reason": reason})
        if hard and self.transport is not None:
            self.transport.close()

    def abort(self) -> None:
        """Drop the socket now (a stalled peer never reads a close frame)."""
        self.closed = True
        if self.transport is not None:
            self.transport.abort()


class MienWebSocketProtocol(WebSocketsSansIOProtocol):
    """uvicorn's websockets-sansio protocol, plus: itself in the ASGI scope (so a tick
    can ask "is this socket full?" and write pre-framed bytes), TCP_USER_TIMEOUT and
    small socket buffers, the fast path for joined members' frames, and an abort (not
    a graceful close that waits on a full buffer) on pong timeout. All of mien's use of
    uvicorn internals is in this class (see the module docstring)."""

    user_timeout_ms = 0  # set per server by websocket_protocol
    max_size = 1 << 20
    sink: Callable[[bytes], None] | None = None  # the joined session's feed
    on_probe: Callable[[int], None] | None = None  # a read probe's Pong (Connection)
    _rx = b""  # an incomplete frame, kept until the rest arrives
    _after_close = 0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        sock = transport.get_extra_info("socket")
        if sock is not None and sock.family in (socket.AF_INET, socket.AF_INET6):
            try:
                if hasattr(socket, "TCP_USER_TIMEOUT"):
                    sock.setsockopt(
                        socket.IPPROTO_TCP, socket.TCP_USER_TIMEOUT, self.user_timeout_ms
                    )
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
            except OSError:
                pass

    def handle_connect(self, event: Any) -> None:
        super().handle_connect(event)
        scope = getattr(self, "scope", None)
        if scope is not None:
            scope["extensions"][PROTOCOL_KEY] = self

    def install(self, sink: Callable[[bytes], None]) -> bool:
        """Route binary messages to ``sink`` from now on, if nothing earlier is still in
        uvicorn's ASGI queue (so order holds); False when something is."""
        if not self.queue.empty():
            return False
        self.sink = sink
        return True

    def data_received(self, data: bytes) -> None:
        if self.close_sent:
            # After our close frame the peer has nothing useful to say: if it keeps
            # sending (a flooder ignoring the close), stop parsing and drop it.
            self._after_close += len(data)
            if self._after_close > AFTER_CLOSE_BYTES:
                self.transport.abort()
                return
            super().data_received(data)
            return
        if self.sink is None and self.on_probe is None and not self._rx:
            super().data_received(data)  # not yet a Connection: websockets' own path
            return
        self._parse(self._rx + data if self._rx else data)

    def _parse(self, buf: bytes) -> None:
        """Hand small masked binary frames to the sink (and probe Pongs to the
        connection); every other frame, whole, to websockets' parser (so its parser
        always stands at a frame boundary)."""
        max_size = self.max_size
        n = len(buf)
        pos = 0
        while n - pos >= 2:
            b0 = buf[pos]
            b1 = buf[pos + 1]
            size = b1 & LENGTH
            sink = self.sink
            # the fast path: a whole, masked binary message with a 7-bit length (what
            # framing.parse reads as Frame(BINARY, payload), and nothing else)
            if b0 == BINARY_MESSAGE and size < LENGTH_16 and b1 & MASKED and sink is not None:
                end = pos + HEAD + size
                if end > n:
                    break
                payload = apply_mask(buf[pos + HEAD : end], buf[pos + 2 : pos + HEAD])
                pos = end
                try:
                    sink(payload)
                except (MienError, ProtocolError) as e:
                    self._refuse(refusal(e))
                    return
                continue
            if b0 == PONG_FRAME and b1 == PROBE_PONG and self.on_probe is not None:
                end = pos + HEAD + PROBE_PAYLOAD
                if end > n:
                    break
                payload = apply_mask(buf[pos + HEAD : end], buf[pos + 2 : pos + HEAD])
                if payload[:4] == PROBE_TAG:
                    pos = end
                    self.on_probe(int.from_bytes(payload[4:6], "little"))
                    continue
            try:
                got = framing.read_header(buf, pos)
            except framing.FrameError:
                got = (b0, max_size + 1, 2)  # websockets fails it at the header
            if got is None:
                break
            _, size, head = got
            end = pos + head + size
            if size > max_size:
                # too big: websockets fails it at the header (close 1009)
                self.sink = None
                self._rx = b""
                super().data_received(buf[pos:])
                return
            if end > n:
                break
            if b0 & framing.OPCODE in MESSAGE_OPCODES and not b0 & framing.FIN:
                self.sink = None  # a fragmented message: websockets assembles it
            super().data_received(buf[pos:end])
            pos = end
            if self.close_sent or self.transport.is_closing():
                self._rx = b""
                return
        self._rx = buf[pos:] if pos < n else b""

    def _refuse(self, r: Refusal) -> None:
        """The session refused a message: stop parsing and let the ASGI task close
        (uvicorn coupling: an event in its private receive queue)."""
        self.sink = None
        self._rx = b""
        event: Any = {"type": REFUSAL, "refusal": r}
        self.queue.put_nowait(event)
        self.transport.pause_reading()

    def keepalive_timeout(self) -> None:
        super().keepalive_timeout()
        self.transport.abort()

    def send_receive_event_to_app(self) -> None:
        """A whole message for the ASGI side. A text message that is not UTF-8 is failed
        with 1007 (RFC 6455 8.1) as uvicorn does, but logged in one line: uvicorn logs a
        full traceback for each, which any client can make it write."""
        if self.curr_msg_data_type == "text" and not self.close_sent:
            data = self.frames[0] if len(self.frames) == 1 else b"".join(self.frames)
            try:
                data.decode()  # text messages are the rare control messages
            except UnicodeDecodeError as e:
                self.frames = []
                peer = f"{self.client[0]}:{self.client[1]}" if self.client else "?"
                log.info(
                    "websocket %s: invalid UTF-8 at byte %d of a text message; closed 1007",
                    peer,
                    e.start,
                )
                self.conn.send_close(1007, "invalid UTF-8 in a text message")
                self.handle_parser_exception()
                return
        super().send_receive_event_to_app()


def websocket_protocol(settings: Settings) -> type[MienWebSocketProtocol]:
    """``MienWebSocketProtocol`` with this server's send timeout and frame cap."""
    return type(
        "MienWebSocketProtocol",
        (MienWebSocketProtocol,),
        {
            "user_timeout_ms": int(settings.send_timeout_s * 1000),
            "max_size": settings.max_frame_bytes,
        },
    )


def uvicorn_hook_problems() -> list[str]:
    """What ``MienWebSocketProtocol`` needs of uvicorn's (internal) websockets-sansio
    protocol and does not find: the methods it overrides, and on an instance the
    transport, ``close_sent`` and the ASGI receive queue. Empty when all is there."""
    from uvicorn.config import Config
    from uvicorn.server import ServerState

    problems = []
    for name in (
        "connection_made",
        "handle_connect",
        "data_received",
        "keepalive_timeout",
        "send_receive_event_to_app",
        "handle_parser_exception",
    ):
        if not callable(getattr(WebSocketsSansIOProtocol, name, None)):
            problems.append(f"WebSocketsSansIOProtocol.{name} is gone")
    if "data" not in inspect.signature(WebSocketsSansIOProtocol.data_received).parameters:
        problems.append("WebSocketsSansIOProtocol.data_received(data) changed its signature")

    async def app(scope: Any, receive: Any, send: Any) -> None:  # never called
        return None

    config = Config(app=app, ws="websockets-sansio", lifespan="off")
    config.load()
    loop = asyncio.new_event_loop()
    try:
        proto = WebSocketsSansIOProtocol(config, ServerState(), {}, _loop=loop)
    finally:
        loop.close()
    if not isinstance(getattr(proto, "queue", None), asyncio.Queue):
        problems.append("the protocol has no asyncio.Queue `queue` (the ASGI receive queue)")
    if getattr(proto, "close_sent", None) is not False:
        problems.append("the protocol has no `close_sent` flag (False before a close)")
    if not hasattr(proto, "transport"):
        problems.append("the protocol keeps no `transport`")
    return problems


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """Keyword arguments for ``uvicorn.Config``/``uvicorn.run`` that the realtime side
    relies on: the protocol above, no permessage-deflate, the frame cap, keepalive; and
    the HTTP side's guards (``http_guard.uvicorn_options``: deadlines, per-address cap,
    the accept loop, no uvicorn proxy headers)."""
    return {
        "ws": websocket_protocol(settings),
        "ws_per_message_deflate": False,
        "ws_max_size": settings.max_frame_bytes,
        "ws_ping_interval": min(settings.ping_interval_s, 25.0),
        "ws_ping_timeout": min(settings.ping_timeout_s, 20.0),
        **http_guard.uvicorn_options(settings),
    }
