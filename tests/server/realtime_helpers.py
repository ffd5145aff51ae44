"""Fixtures for the realtime tests: a dict-backed Directory, a minimal FastAPI app built
from ``Realtime`` (what ``create_app`` does, without the store), served by real uvicorn
on 127.0.0.1 with an ephemeral port (in-process or in a subprocess), and a small client
that does the Hello / Roster / Snapshot dance with real ``websockets`` connections.

Run as a script it serves the app in this process and prints the port (subprocess use):
``python realtime_helpers.py '<settings json>' '<directory json>'``."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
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
from mien_protocol.manifest import manifest_url
from mien_protocol.messages import (
    DEFAULT_FIELDS,
    AvatarEntry,
    Delta,
    Fields,
    Hello,
    RoomFrame,
    Roster,
    Snapshot,
)
from mien_protocol.quant import apply_delta
from mien_server import framing
from mien_server.auth import sign
from mien_server.directory import AvatarInfo, Revocation, RoomInfo
from mien_server.framing import Opcode
from mien_server.realtime import Realtime
from mien_server.settings import Settings
from mien_server.ws import uvicorn_options

SECRET = "test-secret-for-realtime"


@dataclass
class MemoryDirectory:
    rooms: dict[str, RoomInfo] = field(default_factory=dict)
    avatars: dict[str, AvatarInfo] = field(default_factory=dict)
    delay_s: float = 0.0
    revocations: list[Revocation] = field(default_factory=list)
    manifests: dict[str, dict[str, str]] = field(default_factory=dict)  # URL -> assets put

    async def room(self, room_id: str) -> RoomInfo | None:
        if self.delay_s:
            await asyncio.sleep(self.delay_s)
        return self.rooms.get(room_id)

    async def avatar(self, avatar_id: str) -> AvatarInfo | None:
        return self.avatars.get(avatar_id)

    async def put_manifest(self, avatar_id: str, assets: dict[str, str]) -> str | None:
        url = manifest_url(assets)
        self.manifests[url] = dict(assets)
        return url

    async def token_refusal(self, room_id: str, jti: str, issued_at: float) -> str | None:
        hit = any(r.refuses(room_id, jti, issued_at) for r in self.revocations)
        return "token revoked" if hit else None

    async def revocations_since(self, cursor: int | None) -> tuple[int, list[Revocation]]:
        if cursor is None:
            return len(self.revocations), []
        return len(self.revocations), self.revocations[cursor:]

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


def rest_join_token(c: Any, room: dict[str, Any], *avatars: dict[str, Any]) -> str:
    """A join token from the REST API (``c``: an httpx client on the server) for ``room``
    (as POST /api/rooms made it, with its room_key) driving ``avatars`` (as POST
    /api/avatars made them); none: a viewer's."""
    r = c.post(
        f"/api/rooms/{room['id']}/tokens",
        json={"avatars": [{"id": a["id"], "owner_token": a["owner_token"]} for a in avatars]},
        headers={"X-Room-Key": room["room_key"]},
    )
    assert r.status_code == 201, r.text
    return str(r.json()["token"])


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


def _config(app: FastAPI, s: Settings, stock: bool = False) -> uvicorn.Config:
    options = uvicorn_options(s)
    if stock:  # uvicorn's own protocol: no transport in the scope, no socket options
        options["ws"] = "websockets-sansio"
    return uvicorn.Config(
        app, host="127.0.0.1", port=s.port, log_level="warning", lifespan="on", **options
    )


@dataclass
class Served:
    url: str  # ws://127.0.0.1:PORT
    http: str  # http://127.0.0.1:PORT
    rt: Realtime | None = None
    pid: int | None = None


@contextlib.asynccontextmanager
async def serve(s: Settings, d: Any, *, stock: bool = False) -> AsyncIterator[Served]:
    """The app on real uvicorn in this event loop."""
    app, rt = make_app(s, d)
    server = uvicorn.Server(_config(app, s, stock))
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
    state: dict[int, Fields] = field(default_factory=dict)  # slot -> full state held

    def __post_init__(self) -> None:
        self._hold(self.snapshot)

    def _hold(self, msg: Any) -> Any:
        """Keep the room state and give RoomFrames back with every delta entry (protocol
        v3) replaced by the absolute fields it stands for, so tests read values."""
        if isinstance(msg, Snapshot):
            got = {e.slot: e.fields for e in msg.entries}
            self.state = {
                j.slot: DEFAULT_FIELDS.merge(got.get(j.slot, Fields()))  # type: ignore[arg-type]
                for j in msg.members
            }
        elif isinstance(msg, RoomFrame):
            for s in msg.leaves:
                self.state.pop(s, None)
            for j in msg.joins:
                self.state[j.slot] = DEFAULT_FIELDS
            updates = []
            for e in msg.updates:
                f = e.fields
                base = self.state.get(e.slot, DEFAULT_FIELDS)
                if isinstance(f, Delta):
                    f = apply_delta(base, f)
                self.state[e.slot] = base.merge(f)
                updates.append(AvatarEntry(e.slot, f))
            msg = dataclasses.replace(msg, updates=tuple(updates))
        return msg

    async def binary(self, timeout: float = 2.0) -> Any:
        """The next binary message, decoded (text messages are skipped); RoomFrames come
        with absolute entries (see ``_hold``)."""
        deadline = time.monotonic() + timeout
        while True:
            raw = await asyncio.wait_for(self.ws.recv(), max(0.01, deadline - time.monotonic()))
            if isinstance(raw, bytes):
                return self._hold(decode(raw))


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


async def flood(port: int, tok: str, counts: dict[str, int]) -> None:
    """A valid driver writing StateUpdates for its slot as fast as TCP takes them,
    reconnecting at once when the server cuts it off (4008), 50 ms after a refusal."""
    from mien_protocol.codec import encode
    from mien_protocol.messages import Fields, StateUpdate

    loop = asyncio.get_running_loop()
    while True:
        try:
            sock = await raw_handshake(port, tok)
        except ConnectionError:
            counts["refused"] += 1
            await asyncio.sleep(0.05)
            continue
        try:
            (slot,) = (await raw_roster(sock)).driven
            burst = client_frame(encode(StateUpdate(slot, Fields(gaze=(0.1, 0.1))))) * 2000
            counts["floods"] += 1
            while True:
                await loop.sock_sendall(sock, burst)
        except (OSError, AssertionError):
            pass
        finally:
            sock.close()


class Flooder:
    """``flood`` in its own process, idle until ``toggle`` (SIGUSR1) starts or stops it."""

    def __init__(self, port: int, tok: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--flood", str(port), tok],
            stdout=subprocess.PIPE,
            text=True,
        )
        self.counts: dict[str, int] = {}

    async def ready(self) -> None:
        assert self.proc.stdout is not None
        line = await asyncio.to_thread(self.proc.stdout.readline)
        assert line.startswith("READY"), line

    def toggle(self) -> None:
        import signal

        self.proc.send_signal(signal.SIGUSR1)

    async def stop(self) -> dict[str, int]:
        self.proc.terminate()
        out, _ = await asyncio.to_thread(self.proc.communicate, None, 10)
        for line in out.splitlines():
            k, _, v = line.partition(" ")
            if v.isdigit():
                self.counts[k] = int(v)
        return self.counts


def _flood_main(port: int, tok: str) -> None:
    import signal

    counts = {"floods": 0, "refused": 0}

    async def run() -> None:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        task: asyncio.Task[None] | None = None

        def toggle() -> None:
            nonlocal task
            if task is None:
                task = asyncio.create_task(flood(port, tok, counts))
            else:
                task.cancel()
                task = None

        loop.add_signal_handler(signal.SIGTERM, stop.set)
        loop.add_signal_handler(signal.SIGUSR1, toggle)
        print("READY", flush=True)
        await stop.wait()
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    asyncio.run(run())
    for k, v in counts.items():
        print(k, v, flush=True)


def _main() -> None:
    if sys.argv[1] == "--flood":
        _flood_main(int(sys.argv[2]), sys.argv[3])
        return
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


# -- raw websocket clients: a flooder and a stalled reader -------------------------------


def client_frame(payload: bytes, opcode: int = Opcode.BINARY) -> bytes:
    """A masked client frame (mask key 0: the payload goes out as is)."""
    return framing.serialize(Opcode(opcode), payload, mask=bytes(4))


async def raw_handshake(port: int, tok: str, *, rcvbuf: int | None = None) -> Any:
    """A non-blocking socket that has completed the upgrade and sent its Hello; the caller
    decides whether it ever reads again."""
    import socket

    loop = asyncio.get_running_loop()
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.setblocking(False)
    await loop.sock_connect(sock, ("127.0.0.1", port))
    request = (
        f"GET /ws?token={tok} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
        "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        "Sec-WebSocket-Version: 13\r\n\r\n"
    ).encode()
    await loop.sock_sendall(sock, request)
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = await loop.sock_recv(sock, 1)  # byte by byte: leave frames unread
        if not chunk:
            raise ConnectionError("closed during handshake")
        head += chunk
    if not head.startswith(b"HTTP/1.1 101"):
        raise ConnectionError(head.decode("latin-1").splitlines()[0])
    hello = encode_control(Hello(PROTOCOL_VERSION, tok)).encode()
    await loop.sock_sendall(sock, client_frame(hello, opcode=Opcode.TEXT))
    return sock


async def raw_roster(sock: Any) -> Roster:
    """Read the server's first message (the Roster) off a raw socket, and nothing more."""
    loop = asyncio.get_running_loop()

    async def take(n: int) -> bytes:
        out = b""
        while len(out) < n:
            chunk = await loop.sock_recv(sock, n - len(out))
            if not chunk:
                raise ConnectionError("closed before the roster")
            out += chunk
        return out

    head = await take(2)
    if head[1] & framing.LENGTH == framing.LENGTH_16:
        head += await take(2)
    got = framing.read_header(head)
    assert got is not None
    b0, n, _ = got
    roster = decode_control((await take(n)).decode())
    assert b0 == framing.TEXT_MESSAGE and isinstance(roster, Roster), roster
    return roster


if __name__ == "__main__":
    _main()
