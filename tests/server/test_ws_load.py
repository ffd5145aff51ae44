"""Limits under load, against a server in its own process (real uvicorn on 127.0.0.1):
a flooding client does not move other clients' p99, and stalled clients are closed and
their sockets released while fast clients keep a low p99 and the server's RSS stays
bounded. Latency = from a sender's write to a receiver decoding the frame holding it
(same clock: all clients live in this process)."""

from __future__ import annotations

import asyncio
import contextlib
import random
import socket
import time

import psutil
import pytest
from realtime_helpers import (
    Client,
    Flooder,
    directory,
    join,
    raw_handshake,
    serve,
    serve_subprocess,
    settings,
    token,
)

from mien_protocol.codec import encode
from mien_protocol.messages import Fields, RoomFrame, StateUpdate

pytestmark = pytest.mark.slow


class Probes:
    """Fast clients, each driving one avatar at ``hz`` with a counter in ``wrinkle``; every
    one of them also receives, and records the latency of every update it sees."""

    def __init__(self, clients: list[Client], hz: float, extra: Fields | None = None) -> None:
        self.clients = clients
        self.hz = hz
        self.extra = extra or Fields()
        self.sent: dict[tuple[int, int], float] = {}
        self.latencies: list[float] = []
        self.recording = False
        self.rng = random.Random(7)

    async def send_loop(self, c: Client, slot: int, stop: asyncio.Event) -> None:
        k = 0
        while not stop.is_set():
            k = k % 255 + 1
            f = self.extra.merge(Fields(wrinkle=k / 255))
            self.sent[(slot, k)] = time.perf_counter()
            await c.ws.send(encode(StateUpdate(slot, f)))
            # random gaps (mean 1/hz): sample every phase of the tick, not one
            await asyncio.sleep(self.rng.uniform(0, 2 / self.hz))

    async def recv_loop(self, c: Client, stop: asyncio.Event) -> None:
        while not stop.is_set():
            try:
                msg = await c.binary(timeout=0.5)
            except TimeoutError:
                continue
            now = time.perf_counter()
            if isinstance(msg, RoomFrame) and self.recording:
                for e in msg.updates:
                    if e.fields.wrinkle is not None:
                        t = self.sent.get((e.slot, round(e.fields.wrinkle * 255)))
                        if t is not None:
                            self.latencies.append(now - t)

    @contextlib.asynccontextmanager
    async def running(self) -> object:
        stop = asyncio.Event()
        tasks = []
        for c in self.clients:
            (slot,) = c.roster.driven
            tasks.append(asyncio.create_task(self.send_loop(c, slot, stop)))
            tasks.append(asyncio.create_task(self.recv_loop(c, stop)))
        try:
            yield self
        finally:
            stop.set()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def measure(self, seconds: float) -> float:
        """p99 latency (s) over ``seconds``."""
        self.latencies = []
        self.recording = True
        await asyncio.sleep(seconds)
        self.recording = False
        return p99(self.latencies)


async def test_a_flooding_client_does_not_move_others_p99() -> None:
    d = directory(avatars=8)
    with serve_subprocess({"tick_hz": 30.0}, d) as srv:
        port = int(srv.url.rsplit(":", 1)[1])
        clients = [await join(srv.url, token(avatars=(f"a{i}",))) for i in range(5)]
        probes = Probes(clients, hz=30)
        base: list[float] = []
        flooded: list[float] = []
        # the flooder (a valid driver of a7) runs in its own process
        flooder = Flooder(port, token(avatars=("a7",)))
        await flooder.ready()
        async with probes.running():
            await asyncio.sleep(0.5)
            # interleaved windows, so load from outside this test hits both alike
            for _ in range(3):
                await probes.measure(1.0)
                base += probes.latencies
                flooder.toggle()
                await probes.measure(1.0)
                flooded += probes.latencies
                flooder.toggle()
        counts = await flooder.stop()
        floods, refused = counts["floods"], counts["refused"]
        for c in clients:
            await c.ws.close()
    p_base, p_flood = p99(base), p99(flooded)
    print(
        f"p99 without flood {p_base * 1e3:.1f} ms, with flood {p_flood * 1e3:.1f} ms, "
        f"{floods} flooding connections, {refused} refused reconnects"
    )
    assert floods >= 3  # each was cut off (4008); reconnects are kept out a while
    assert p_flood - p_base <= 0.010


def p99(samples: list[float]) -> float:
    assert len(samples) > 100, len(samples)
    return sorted(samples)[int(len(samples) * 0.99)]


def _established(pid: int, port: int) -> int:
    conns = psutil.Process(pid).net_connections(kind="tcp")
    return sum(
        1 for c in conns if c.laddr and c.laddr.port == port and c.status == psutil.CONN_ESTABLISHED
    )


async def test_stalled_clients_are_released_while_fast_ones_stay_fast() -> None:
    # pings off, so the send timeout alone must catch the stalled readers
    overrides = {
        "tick_hz": 30.0,
        "max_connections_per_client": 1000,
        "send_timeout_s": 2.0,
        "ping_interval_s": 0.0,
    }
    d = directory(avatars=8)
    with serve_subprocess(overrides, d) as srv:
        assert srv.pid is not None
        port = int(srv.url.rsplit(":", 1)[1])
        server = psutil.Process(srv.pid)
        clients = [await join(srv.url, token(avatars=(f"a{i}",))) for i in range(5)]
        # ~400 bytes per avatar update: the stalled readers' buffers fill within seconds
        big = Fields(expressions=tuple((i, 0.5) for i in range(8, 208)))
        probes = Probes(clients, hz=30, extra=big)
        async with probes.running():
            await asyncio.sleep(1.0)
            base_rss = server.memory_info().rss
            stalled: list[socket.socket] = []
            for _ in range(200):
                stalled.append(await raw_handshake(port, token(), rcvbuf=4096))
            assert _established(srv.pid, port) >= 205
            peak = 0
            p99s = []
            for _ in range(4):
                p99s.append(await probes.measure(2.0))
                peak = max(peak, server.memory_info().rss)
            left = _established(srv.pid, port)
        for s in stalled:
            s.close()
        for c in clients:
            await c.ws.close()
    print(
        f"p99 per 2 s: {[round(p * 1e3, 1) for p in p99s]} ms; RSS +"
        f"{(peak - base_rss) / 2**20:.1f} MiB; established after 8 s: {left}"
    )
    assert left <= 5 + 5  # the 200 stalled sockets are gone on the server's side
    assert max(p99s) < 0.050
    assert peak < base_rss + 64 * 2**20


async def test_a_client_that_never_answers_pings_is_dropped() -> None:
    s = settings(ping_interval_s=0.4, ping_timeout_s=0.4)
    async with serve(s, directory()) as srv:
        assert srv.rt is not None
        port = int(srv.url.rsplit(":", 1)[1])
        mute = await raw_handshake(port, token())  # never reads, so never pongs
        live = await join(srv.url, token())  # websockets answers pings by itself
        await asyncio.sleep(0.2)
        assert len(srv.rt.connections) == 2
        await asyncio.sleep(1.6)
        assert len(srv.rt.connections) == 1  # the mute one is gone, the live one stays
        await live.ws.close()
        mute.close()
