"""Readiness and the SIGTERM drain (docs/DEPLOY.md).

``Readiness`` is what ``/readyz`` answers: *starting* until the lifespan has opened the
store and started the realtime side, *serving* after, *draining* from the first SIGTERM
on. ``/healthz`` stays liveness (the process and its store answer) and ignores all this.

``drain(realtime, settings)`` is what a SIGTERM starts (``commands.MienServer``): readiness
goes false at once, so a load balancer's health check takes the node out; new websocket
handshakes are refused with HTTP 503 (a joined-but-unseated one closes with 1012); after
``drain_delay_s`` every live websocket gets an error message and a close 1012 ("service
restart") with a reason; the close handshakes are awaited until a second before
``drain_s`` is up, and whatever is left is aborted. Then uvicorn's own shutdown runs
(listeners closed, lifespan shutdown: the realtime side's ``stop``, the store) with the
rest of the grace, and ``mien serve`` exits 0."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass
from typing import Literal

from mien_protocol.codec import encode_control
from mien_protocol.errors import CloseCode
from mien_protocol.messages import ErrorMessage

from .realtime import Realtime
from .settings import Settings

log = logging.getLogger("mien.server")

State = Literal["starting", "serving", "draining"]
DRAIN_REASON = "server draining for a restart; reconnect"
CLOSE_MARGIN_S = 1.0  # of drain_s, kept for uvicorn's shutdown after the close handshakes
POLL_S = 0.05


@dataclass
class Readiness:
    """Whether this node should be sent new clients (``/readyz``)."""

    state: State = "starting"
    reason: str = "starting: the store and the realtime side are being opened"
    since: float = 0.0  # time.monotonic() of the last change

    def set(self, state: State, reason: str) -> None:
        self.state = state
        self.reason = reason
        self.since = time.monotonic()

    @property
    def ready(self) -> bool:
        return self.state == "serving"


async def drain(
    rt: Realtime, settings: Settings, readiness: Readiness, *, reason: str = DRAIN_REASON
) -> int:
    """Take this node out of service (see the module doc); returns the websockets closed.
    Returns by ``drain_s - CLOSE_MARGIN_S`` (at least half the grace) after it started."""
    loop = asyncio.get_running_loop()
    started = loop.time()
    grace = settings.drain_s
    close_by = started + max(grace / 2, grace - CLOSE_MARGIN_S)
    readiness.set("draining", f"draining: {reason}")
    rt.draining = reason  # admit() and join() refuse from now on
    log.info(
        "SIGTERM: draining %d websockets (readyz 503; exit within %.1f s)",
        len(rt.connections),
        grace,
    )
    delay = min(settings.drain_delay_s, max(0.0, close_by - loop.time()))
    if delay > 0:
        await asyncio.sleep(delay)
    conns = [c for c in rt.connections if not c.closed]
    note = encode_control(ErrorMessage(int(CloseCode.SERVICE_RESTART), reason))
    for conn in conns:
        rt.count_close(CloseCode.SERVICE_RESTART)
        if conn.writable():
            conn.send([note])
    await asyncio.gather(
        *(conn.close(int(CloseCode.SERVICE_RESTART), reason) for conn in conns),
        return_exceptions=True,
    )
    # the endpoints leave their rooms (and drop out of rt.connections) as the clients
    # answer the close frame; a client that never answers is aborted at close_by
    while rt.connections and loop.time() < close_by:
        await asyncio.sleep(POLL_S)
    left = list(rt.connections)
    for conn in left:
        with contextlib.suppress(Exception):
            conn.abort()
    log.info(
        "drained: %d websockets closed with 1012 in %.2f s (%d aborted)",
        len(conns),
        loop.time() - started,
        len(left),
    )
    return len(conns)
