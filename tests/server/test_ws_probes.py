"""Read probes (a tagged websocket Ping after frames; the Pong says "read up to here"):
a member that stops reading is skipped within about a tick instead of being fed through
kernel buffers, so when it reads again it gets the newest state, not a backlog; and one
that never reads again is closed as a slow consumer, not kept forever."""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import Any

import pytest
from realtime_helpers import client_frame, directory, join, raw_handshake, serve, settings, token

from mien_protocol.codec import decode
from mien_protocol.messages import Fields, RoomFrame, Snapshot, StateUpdate

pytestmark = pytest.mark.slow


class RawReader:
    """A websocket client on a raw socket that reads only when told to, answers Pings as
    every websocket client does, and keeps the driver's wrinkle counter it has seen."""

    def __init__(self, sock: Any) -> None:
        self.sock = sock
        self.buf = bytearray()
        self.frames_before_snapshot = 0
        self.seen: list[tuple[str, int]] = []  # (kind, counter) in arrival order

    async def read_available(self, seconds: float) -> None:
        loop = asyncio.get_running_loop()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                chunk = await asyncio.wait_for(loop.sock_recv(self.sock, 1 << 16), 0.05)
            except TimeoutError:
                continue
            if not chunk:
                return
            self.buf += chunk
            await self._parse(loop)

    async def _parse(self, loop: asyncio.AbstractEventLoop) -> None:
        buf = self.buf
        while len(buf) >= 2:
            n, head = buf[1] & 0x7F, 2
            if n == 126:
                if len(buf) < 4:
                    return
                n, head = int.from_bytes(buf[2:4], "big"), 4
            elif n == 127:
                if len(buf) < 10:
                    return
                n, head = int.from_bytes(buf[2:10], "big"), 10
            if len(buf) < head + n:
                return
            op, payload = buf[0] & 0x0F, bytes(buf[head : head + n])
            del buf[: head + n]
            if op == 0x9:
                await loop.sock_sendall(self.sock, client_frame(payload, opcode=0xA))
            elif op == 0x2:
                msg = decode(payload)
                if isinstance(msg, Snapshot):
                    got = [e.fields for e in msg.entries if e.slot == 0]
                    self.seen.append(("snapshot", _counter(got[0]) if got else 0))
                elif isinstance(msg, RoomFrame):
                    for e in msg.updates:
                        if e.slot == 0 and isinstance(e.fields, Fields) and e.fields.head:
                            self.seen.append(("frame", _counter(e.fields)))


def _counter(f: Any) -> int:
    return int(f.head[0]) + 127 if f.head else -1


async def test_a_reader_that_pauses_resumes_at_the_newest_state() -> None:
    async with serve(settings(tick_hz=30.0), directory(avatars=2)) as srv:
        port = int(srv.url.rsplit(":", 1)[1])
        driver = await join(srv.url, token(avatars=("a0",)))
        reader = RawReader(await raw_handshake(port, token()))
        big = tuple((i, 0.5) for i in range(8, 208))  # 400 bytes an update: absolute entries
        stop = asyncio.Event()
        sent: list[int] = []

        async def drive() -> None:
            k = 0
            while not stop.is_set():
                k = (k + 37) % 255  # steps that never fit a delta: the counter reads absolute
                sent.append(k)
                f = Fields(head=(float(k - 127), 0.0, 0.0), expressions=big)
                await driver.ws.send(encode_update(f))
                await asyncio.sleep(1 / 40)

        task = asyncio.create_task(drive())
        await reader.read_available(1.0)
        assert reader.seen, "the reader got nothing while reading"
        await asyncio.sleep(1.5)  # stops reading: 60 updates of ~400 bytes go by
        at_resume = sent[-1]
        reader.seen.clear()
        await reader.read_available(0.5)
        stop.set()
        await task
        kinds = [k for k, _ in reader.seen]
        assert "snapshot" in kinds, kinds
        stale = kinds.index("snapshot")
        # what sat in kernel buffers when the server stopped writing: about a tick of
        # frames, not the 1.5 s (60 frames) a server without read probes would have queued
        assert stale <= 8, f"{stale} old frames before the Snapshot"
        fresh = reader.seen[stale][1]
        assert fresh in sent[sent.index(at_resume) - 3 :], "the Snapshot is not the newest state"
        await driver.ws.close()
        reader.sock.close()


def encode_update(f: Fields) -> bytes:
    from mien_protocol.codec import encode

    return encode(StateUpdate(0, f))


async def test_a_member_that_never_reads_again_is_closed_as_slow() -> None:
    s = settings(tick_hz=30.0, send_timeout_s=1.0, ping_interval_s=0.0)
    async with serve(s, directory(avatars=2)) as srv:
        assert srv.rt is not None
        port = int(srv.url.rsplit(":", 1)[1])
        driver = await join(srv.url, token(avatars=("a0",)))
        mute = await raw_handshake(port, token())  # reads nothing, answers nothing

        async def read_all() -> None:  # the driver reads what it is sent, as clients do
            with contextlib.suppress(Exception):
                while True:
                    await driver.ws.recv()

        reading = asyncio.create_task(read_all())
        big = tuple((i, 0.5) for i in range(8, 208))
        for k in range(80):
            await driver.ws.send(encode_update(Fields(head=(float(k), 0.0, 0.0), expressions=big)))
            await asyncio.sleep(1 / 40)
        assert len(srv.rt.connections) == 1, "the mute member is still connected"
        await driver.ws.close()
        await reading
        mute.close()
