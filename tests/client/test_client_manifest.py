"""The headless client speaks protocol v5 (issue 15): its Rosters name each member's asset
manifest, which it fetches once per URL before applying the Roster, so ``mien watch`` draws
the faces as before; ``mien record`` keeps each avatar's resolved {file: URL} map in its
AVATAR records; ``mien bot`` (which draws no one) fetches none; a Roster whose manifest
is not an /assets/<sha256> URL is refused with the protocol's error (4400)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import httpx
import moderngl
import numpy as np
import pytest
import uvicorn
from client_helpers import ServerThread
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from mien_client.access import RoomAccess, resolve
from mien_client.bot import Bot
from mien_client.client import RoomClient
from mien_client.errors import ConnectionFailed
from mien_client.recorder import record
from mien_client.recording import read_recording
from mien_client.rest import Api, AssetCache
from mien_client.watch import LiveStage
from mien_protocol.manifest import manifest_url

CELL = 96


async def _rest_assets(api: Api, avatar_id: str) -> dict[str, str]:
    r = await api.request("GET", f"/api/avatars/{avatar_id}", "reading the avatar")
    assets: dict[str, str] = r.json()["assets"]
    return assets


def _count_manifest_gets(api: Api, urls: set[str]) -> list[str]:
    """The manifest GETs ``api`` makes from now on (an httpx event hook)."""
    got: list[str] = []

    async def hook(request: httpx.Request) -> None:
        if request.url.path in urls:
            got.append(request.url.path)

    api.http.event_hooks["request"].append(hook)
    return got


@pytest.mark.gl
async def test_watch_draws_faces_from_a_v5_roster(
    server: ServerThread, gl: moderngl.Context, tmp_path: Path
) -> None:
    async with Api(server.url) as api:
        # two bots of the same seed and name: the same files, so the same manifest
        bots = [await Bot.join(server.url, "v5-watch", seed=s, api=api) for s in (3, 3, 4)]
        try:
            wanted = {b.avatar_id: await _rest_assets(api, b.avatar_id) for b in bots}
            urls = {manifest_url(a) for a in wanted.values()}
            assert len(urls) == 2, "the twins share a manifest"
            assert all(b.client.manifests == {} for b in bots), "bots fetch no manifests"
            access = await resolve(api, "v5-watch")
            # the watcher with an empty asset cache of its own: every fetch is counted
            async with Api(server.url, cache=AssetCache(tmp_path / "cache")) as wapi:
                gets = _count_manifest_gets(wapi, urls)
                texts: list[str] = []
                live = LiveStage(wapi, access, gl, CELL)
                live.client.tap = lambda raw, _t: texts.append(raw) if isinstance(raw, str) else 0
                await live.start()
                try:
                    await live.wait_loaded(3, timeout=20)
                    picture = np.asarray(live.picture().convert("RGB"), dtype=np.float64)
                    view_assets = dict(live.client.view.assets)
                finally:
                    await live.close()
        finally:
            for b in bots:
                await b.close()
    roster = json.loads(next(t for t in texts if t.startswith('{"type":"roster"')))
    assert roster["version"] == 5
    assert {m["avatar_id"]: m["manifest"] for m in roster["members"]} == {
        a: manifest_url(assets) for a, assets in wanted.items()
    }
    assert not any("assets" in m for m in roster["members"])
    assert view_assets == wanted  # resolved: what v1-v4 carried inline
    assert sorted(gets) == sorted(urls), "one fetch per distinct manifest"
    # three faces drawn (not the empty stage's one colour)
    assert picture.std() > 10


async def test_a_recording_of_a_v5_room_keeps_each_avatars_assets(
    server: ServerThread, tmp_path: Path
) -> None:
    async with Api(server.url) as api:
        bot = await Bot.join(server.url, "v5-record", seed=6, api=api)
        try:
            access = await resolve(api, "v5-record")
            out = tmp_path / "room.rec"
            await record(api, access, out, duration=1.0)
            assets = await _rest_assets(api, bot.avatar_id)
        finally:
            await bot.close()
    rec = read_recording(out)
    assert rec.header["protocol"] == 5
    assert rec.avatars == {bot.avatar_id: assets}


BAD_ROSTER = json.dumps(
    {
        "type": "roster",
        "version": 5,
        "room": "r",
        "members": [{"slot": 0, "avatar_id": "a", "manifest": "/assets/sha256-" + "a" * 64}],
        "driven": [],
        "expression_library": "",
    }
)


async def test_a_v5_roster_with_a_malformed_manifest_is_refused() -> None:
    """A hostile server's Roster: the client closes 4400 and says what was wrong."""
    closed: list[int | None] = []

    async def tokens(_request: Request) -> JSONResponse:
        return JSONResponse({"token": "t"}, status_code=201)

    async def ws(websocket: WebSocket) -> None:
        await websocket.accept(subprotocol="mien")
        hello = json.loads(await websocket.receive_text())
        assert hello["version"] == 5
        await websocket.send_text(BAD_ROSTER)
        try:
            await websocket.receive_text()
        except WebSocketDisconnect as e:
            closed.append(e.code)

    app = Starlette(
        routes=[
            Route("/api/rooms/{room}/tokens", tokens, methods=["POST"]),
            WebSocketRoute("/ws", ws),
        ]
    )
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
    task = asyncio.create_task(server.serve())
    try:
        while not server.started:
            await asyncio.sleep(0.01)
        port = server.servers[0].sockets[0].getsockname()[1]
        async with Api(f"http://127.0.0.1:{port}") as api:
            client = RoomClient(api, RoomAccess("r", key="k"), reconnect=False)
            with pytest.raises(ConnectionFailed) as e:
                await client.start()
            await client.close()
        assert "roster.members[0]: field 'manifest' must be an /assets/<sha256> URL" in str(e.value)
        for _ in range(100):
            if closed:
                break
            await asyncio.sleep(0.02)
        assert closed == [4400]
    finally:
        server.should_exit = True
        await task
