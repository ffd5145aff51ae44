"""The send path's pace and system calls, over real sockets: a room keeps its tick rate when
the event loop runs late (frames keep to a grid instead of each waiting a whole gap after
the previous one ran, and a big room never stretches below one frame a tick), and a read
probe goes out in the same ``transport.write`` (one ``send()``) as the frame it follows."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import time
from typing import Any

import pytest
from realtime_helpers import client_frame, directory, join, raw_handshake, serve, settings, token

from mien_protocol.codec import encode
from mien_protocol.messages import Fields, RoomFrame, StateUpdate
from mien_server.ws import Connection

pytestmark = pytest.mark.slow

TICK = 1 / 30


async def _drive(ws: Any, slot: int, stop: asyncio.Event, every: float = 0.008) -> None:
    k = 0
    while not stop.is_set():
        k += 1
        x = ((k * 7) % 100) / 100 - 0.5
        await ws.send(encode(StateUpdate(slot, Fields(gaze=(x, -x)))))
        await asyncio.sleep(every)


async def _hog(stop: asyncio.Event, busy: float, free: float) -> None:
    """Keep the event loop busy ``busy`` s out of every ``busy + free`` (as reading a
    thousand members' uploads does): the room's timer fires up to ``busy`` late."""
    while not stop.is_set():
        end = time.perf_counter() + busy
        while time.perf_counter() < end:
            pass
        await asyncio.sleep(free)


# Timing on a shared 2-core machine: a stall of the whole test process (seen: 0.2 s at load
# 15) costs frames whatever the server does, so a failed run is retried; the old pacing fails
# every run (15.7-19.0 frames a second, p95 gap 2.45-3.0 ticks, three runs at load 15).
@pytest.mark.flaky(reruns=2)
async def test_a_late_loop_keeps_a_big_room_at_the_tick_rate() -> None:
    # 2 members within 60 writes a second: the room paces itself like one of 1000 members
    # at the default 30,000 (one frame a tick, no faster)
    s = settings(tick_hz=30.0, max_room_writes_per_s=60.0)
    async with serve(s, directory(avatars=2)) as srv:
        driver = await join(srv.url, token(avatars=("a0",)))
        reader = await join(srv.url, token())
        (slot,) = driver.roster.driven
        stop = asyncio.Event()
        tasks = [
            asyncio.create_task(_drive(driver.ws, slot, stop)),
            asyncio.create_task(_hog(stop, busy=0.014, free=0.009)),
        ]
        arrivals: list[float] = []
        start = time.monotonic()
        try:
            while time.monotonic() - start < 3.5:
                msg = await reader.binary(timeout=1.0)
                if isinstance(msg, RoomFrame) and time.monotonic() - start > 0.5:
                    arrivals.append(time.monotonic())
        finally:
            stop.set()
            await asyncio.gather(*tasks)
        gaps = sorted((b - a) / TICK for a, b in itertools.pairwise(arrivals))
        fps = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
        p95 = gaps[int(0.95 * len(gaps))]
        # a loop up to 14 ms late before every frame: the grid holds 30 frames a second,
        # gaps about a tick (29.8 frames a second, p95 gap 1.47 ticks); timing each frame
        # from when the last one ran, stretched up to two ticks, gave 15.7-19.0 and 2.45-3.0
        assert fps >= 27.0, f"{fps:.1f} frames a second, largest gaps {gaps[-5:]}"
        assert p95 <= 2.0, f"p95 gap {p95:.2f} ticks, largest {gaps[-5:]}"
        await driver.ws.close()
        await reader.ws.close()


async def test_a_read_probe_rides_in_the_frames_write() -> None:
    async with serve(settings(tick_hz=30.0), directory(avatars=2)) as srv:
        port = int(srv.url.rsplit(":", 1)[1])
        driver = await join(srv.url, token(avatars=("a0",)))
        (slot,) = driver.roster.driven
        sock = await raw_handshake(port, token())
        loop = asyncio.get_running_loop()
        buf = bytearray()
        got = {"binary": 0, "text": 0, "ping": 0}

        async def read(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                try:
                    chunk = await asyncio.wait_for(loop.sock_recv(sock, 1 << 16), 0.05)
                except TimeoutError:
                    continue
                buf.extend(chunk)
                while len(buf) >= 2:
                    n, head = buf[1] & 0x7F, 2
                    if n == 126:
                        n, head = int.from_bytes(buf[2:4], "big"), 4
                    if len(buf) < head + n:
                        break
                    op, payload = buf[0] & 0x0F, bytes(buf[head : head + n])
                    del buf[: head + n]
                    if op == 0x9:  # answer it, as every websocket client does
                        got["ping"] += 1
                        await loop.sock_sendall(sock, client_frame(payload, opcode=0xA))
                    elif op == 0x2:
                        got["binary"] += 1
                    elif op == 0x1:
                        got["text"] += 1

        await read(0.3)  # the Roster and the Snapshot
        rr = srv.rt.rooms["r0"]
        (conn,) = [c for c, m in rr.room.members.items() if not m.driven]
        assert isinstance(conn, Connection) and conn.transport is not None
        write = conn.transport.write
        writes: list[int] = []

        def counted(data: Any) -> None:
            writes.append(len(data))
            write(data)

        conn.transport.write = counted  # type: ignore[method-assign]
        got.update(binary=0, text=0, ping=0)
        big = tuple((i, 0.5) for i in range(8, 208))  # ~400 bytes an update: probes often
        stop = asyncio.Event()

        async def drive() -> None:
            k = 0
            while not stop.is_set():
                k = (k + 37) % 255
                f = Fields(head=(float(k - 127), 0.0, 0.0), expressions=big)
                await driver.ws.send(encode(StateUpdate(slot, f)))
                await asyncio.sleep(1 / 40)

        task = asyncio.create_task(drive())
        try:
            await read(2.0)
        finally:
            stop.set()
            await task
        await read(0.2)  # what was in flight
        assert got["binary"] >= 30, got
        assert got["ping"] >= 5, f"the server sent too few read probes: {got}"
        # every probe went out with a frame: one write per message the reader saw, less
        # the probes (a server writing each probe alone makes binary + text + ping)
        assert len(writes) <= got["binary"] + got["text"], (got, len(writes))
        with contextlib.suppress(OSError):
            sock.close()
        await driver.ws.close()
