"""Fixtures for the realtime tests: a dict-backed Directory, a minimal FastAPI app built
from ``Realtime`` (what ``create_app`` does, without the store), served by real uvicorn
on 127.0.0.1 with an ephemeral port (in-process or in a subprocess), and a small client
that does the Hello / Roster / Snapshot dance with real ``websockets`` connections.

Run as a script it serves the app in this process and prints the port (subprocess use):
``python realtime_helpers.py '<settings json>' '<directory json>'``."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass, field
from typing import Any

import uvicorn
from fastapi import FastAPI, Response
from websockets.asyncio.client import ClientConnection, connect

from mien_protocol.codec import PROTOCOL_VERSION, decode, decode_control, encode_control
from mien_protocol.messages import Hello, Roster, Snapshot
from mien_server.auth import sign
from mien_server.directory import AvatarInfo, RoomInfo
from mien_server.realtime import Realtime
from mien_server.settings import Settings
from mien_server.ws import uvicorn_options

SECRET = "test-secret-for-realtime"


@dataclass
class MemoryDirectory:
    rooms: dict[str, RoomInfo] = field(default_factory=dict)
    avatars: dict[str, AvatarInfo] = field(default_factory=dict)
    delay_s: float = 0.0

    async def room(self, room_id: str) -> RoomInfo | None:
        if self.delay_s:
            await asyncio.sleep(self.delay_s)
        return self.rooms.get(room_id)

    async def avatar(self, avatar_id: str) -> AvatarInfo | None:
        return self.avatars.get(avatar_id)

    def to_json(self) -> str:
        return json.dumps(
            {
                "rooms": [
                    [r.id, r.name, r.max_members, r.library_version] for r in self.rooms.values()
                ],
                "avatars": [[a.id, a.name, a.assets] for a in self.avatars.values()],
            }
        )

    @classmethod
    def from_json(cls, text: str) -> MemoryDirectory:
        d = json.loads(text)
        return cls(
            rooms={r[0]: RoomInfo(*r) for r in d["rooms"]},
            avatars={a[0]: AvatarInfo(a[0], a[1], dict(a[2])) for a in d["avatars"]},
        )


def directory(rooms: int = 1, avatars: int = 8, max_members: int = 255) -> MemoryDirectory:
    """Rooms r0.., avatars a0.. with two content-addressed assets each."""
    return MemoryDirectory(
        rooms={
            f"r{i}": RoomInfo(f"r{i}", f"room {i}", max_members, "sha256-lib1")
            for i in range(rooms)
        },
        avatars={
            f"a{i}": AvatarInfo(
                f"a{i}",
                f"avatar {i}",
                {"texture": f"/assets/sha256-tex{i}", "uv": f"/assets/sha256-uv{i}"},
            )
            for i in range(avatars)
        },
    )


def token(room: str = "r0", avatars: tuple[str, ...] = (), ttl_s: float = 3600.0) -> str:
    return sign(SECRET, "join", room, avatars, ttl_s=ttl_s)


def settings(**overrides: Any) -> Settings:
    base: dict[str, Any] = {"secret": SECRET, "host": "127.0.0.1", "port": 0}
    base.update(overrides)
    return Settings(**base)


def make_app(s: Settings, d: Any) -> tuple[FastAPI, Realtime]:
    rt = Realtime(s, d, secret=SECRET)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await rt.start()
        try:
            yield
        finally:
            await rt.stop()

    app = FastAPI(lifespan=lifespan)
    app.include_router(rt.router)

    @app.get("/metrics")
    def metrics() -> Response:
        return Response(rt.metrics_text(), media_type="text/plain; version=0.0.4")

    return app, rt


def _config(app: FastAPI, s: Settings) -> uvicorn.Config:
    return uvicorn.Config(
        app,
        host="127.0.0.1",
        port=s.port,
        log_level="warning",
        lifespan="on",
        **uvicorn_options(s),
    )


@dataclass
class Served:
    url: str  # ws://127.0.0.1:PORT
    http: str  # http://127.0.0.1:PORT
    rt: Realtime | None = None
    pid: int | None = None


@contextlib.asynccontextmanager
async def serve(s: Settings, d: Any) -> AsyncIterator[Served]:
    """The app on real uvicorn in this event loop."""
    app, rt = make_app(s, d)
    server = uvicorn.Server(_config(app, s))
    task = asyncio.create_task(server.serve())
    while not server.started:
        if task.done():
            task.result()
        await asyncio.sleep(0.01)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield Served(f"ws://127.0.0.1:{port}", f"http://127.0.0.1:{port}", rt)
    finally:
        server.should_exit = True
        await task


@contextlib.contextmanager
def serve_subprocess(overrides: dict[str, Any], d: MemoryDirectory) -> Iterator[Served]:
    """The app on real uvicorn in its own process (for load, CPU and RSS figures)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, __file__, json.dumps(overrides), d.to_json()],
        stdout=subprocess.PIPE,
        env=env,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if not line.startswith("PORT "):
            raise RuntimeError(f"server did not start: {line!r}")
        port = int(line.split()[1])
        yield Served(f"ws://127.0.0.1:{port}", f"http://127.0.0.1:{port}", pid=proc.pid)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@dataclass
class Client:
    ws: ClientConnection
    roster: Roster
    snapshot: Snapshot
    epoch: int = 0
    seq: int = 0

    async def binary(self, timeout: float = 2.0) -> Any:
        """The next binary message, decoded (text messages are skipped)."""
        deadline = time.monotonic() + timeout
        while True:
            raw = await asyncio.wait_for(self.ws.recv(), max(0.01, deadline - time.monotonic()))
            if isinstance(raw, bytes):
                return decode(raw)


async def join(
    url: str,
    tok: str,
    *,
    origin: str | None = None,
    hello: Hello | None = None,
    **kwargs: Any,
) -> Client:
    """Connect, send Hello, read Roster and Snapshot."""
    ws = await connect(
        f"{url}/ws?token={tok}",
        origin=origin,
        open_timeout=5,  # type: ignore[arg-type]
        **kwargs,
    )
    await ws.send(encode_control(hello or Hello(PROTOCOL_VERSION, tok)))
    roster = decode_control(await asyncio.wait_for(ws.recv(), 5))
    assert isinstance(roster, Roster), roster
    snap = decode(await asyncio.wait_for(ws.recv(), 5))  # type: ignore[arg-type]
    assert isinstance(snap, Snapshot), snap
    return Client(ws, roster, snap, snap.epoch, snap.seq)


def _main() -> None:
    overrides = json.loads(sys.argv[1])
    d = MemoryDirectory.from_json(sys.argv[2])
    s = settings(**overrides)
    app, _ = make_app(s, d)
    config = _config(app, s)
    server = uvicorn.Server(config)

    async def run() -> None:
        task = asyncio.create_task(server.serve())
        while not server.started:
            if task.done():
                task.result()
            await asyncio.sleep(0.01)
        print("PORT", server.servers[0].sockets[0].getsockname()[1], flush=True)
        await task

    asyncio.run(run())


if __name__ == "__main__":
    _main()
