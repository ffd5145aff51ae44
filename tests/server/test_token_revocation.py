"""Revoking join and invite tokens (issue 14, finding 7): ``DELETE
/api/rooms/{id}/tokens/{jti}`` (one token) and ``DELETE /api/rooms/{id}/tokens`` (every
token of the room issued until then), with the room key. The revocation is stored, so it
holds after a restart and on every node sharing the database; a revoked token is refused
at join with 4001 and a reason, and its live session is closed the same way."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest
from realtime_helpers import join
from test_jwt_tokens import refusal
from test_rest_avatars import bundle_files
from websockets.exceptions import ConnectionClosed

from mien_protocol.errors import CloseCode

if TYPE_CHECKING:
    from conftest import LiveServer

SECRET = "revocation-test-secret-0123456789abcdef"


async def mint(c: httpx.AsyncClient, room: dict[str, Any], *avatars: dict[str, Any]) -> Any:
    r = await c.post(
        f"/api/rooms/{room['id']}/tokens",
        json={"avatars": [{"id": a["id"], "owner_token": a["owner_token"]} for a in avatars]},
        headers={"X-Room-Key": room["room_key"]},
    )
    assert r.status_code == 201, r.text
    return r.json()


async def closed_with(ws: Any, timeout: float = 5.0) -> tuple[int, str, str | None]:
    """Read until the server closes: (code, reason, the error message's text before it)."""
    error = None
    try:
        while True:
            raw = await asyncio.wait_for(ws.recv(), timeout)
            if isinstance(raw, str) and json.loads(raw).get("type") == "error":
                error = json.loads(raw).get("reason")
    except ConnectionClosed as e:
        assert e.rcvd is not None
        return e.rcvd.code, e.rcvd.reason, error


@pytest.fixture
def node(server_factory: Any, tmp_path: Path) -> Any:
    return server_factory(data_dir=tmp_path / "node", secret=SECRET)


async def test_revoking_one_token_closes_its_session_and_refuses_it_after(
    node: LiveServer, astronaut_bundle: dict[str, bytes]
) -> None:
    async with httpx.AsyncClient(base_url=node.url, timeout=60) as c:
        room = (await c.post("/api/rooms", json={"name": "revoke"})).json()
        av = (await c.post("/api/avatars/bundle", files=bundle_files(astronaut_bundle))).json()
        doomed = await mint(c, room, av)
        kept = await mint(c, room)
        driver = await join(node.ws_url, doomed["token"])
        viewer = await join(node.ws_url, kept["token"])
        # a stranger, or the wrong key, changes nothing
        r = await c.delete(f"/api/rooms/{room['id']}/tokens/{doomed['jti']}")
        assert (r.status_code, r.json()["error"]["code"]) == (401, "room_key_required")
        r = await c.delete(
            f"/api/rooms/{room['id']}/tokens/{doomed['jti']}", headers={"X-Room-Key": "wrong"}
        )
        assert (r.status_code, r.json()["error"]["code"]) == (403, "bad_room_key")
        r = await c.delete(
            f"/api/rooms/{room['id']}/tokens/{doomed['jti']}",
            headers={"X-Room-Key": room["room_key"]},
        )
        assert r.status_code == 200, r.text
        assert r.json() == {
            "room": room["id"],
            "jti": doomed["jti"],
            "not_before": None,
            "sessions_closed": 1,
        }
        code, reason, error = await closed_with(driver.ws)
        assert (code, reason, error) == (CloseCode.BAD_TOKEN, "token revoked", "token revoked")
        # the viewer's token still works, and its socket is still open
        await asyncio.wait_for(await viewer.ws.ping(), 5)
        await viewer.ws.close()
        assert await refusal(node.ws_url, doomed["token"]) == (CloseCode.BAD_TOKEN, "token revoked")
        # revoking again is harmless; a jti with characters no token may carry is a 422
        again = await c.delete(
            f"/api/rooms/{room['id']}/tokens/{doomed['jti']}",
            headers={"X-Room-Key": room["room_key"]},
        )
        assert again.status_code == 200 and again.json()["sessions_closed"] == 0
        bad = await c.delete(
            f"/api/rooms/{room['id']}/tokens/a%20b", headers={"X-Room-Key": room["room_key"]}
        )
        assert bad.status_code == 422
        # a fresh token for the same avatar joins
        fresh = await mint(c, room, av)
        await (await join(node.ws_url, fresh["token"])).ws.close()


async def test_room_wide_revocation_ends_every_older_token_and_invite(node: LiveServer) -> None:
    async with httpx.AsyncClient(base_url=node.url, timeout=60) as c:
        room = (await c.post("/api/rooms", json={"name": "all"})).json()
        other = (await c.post("/api/rooms", json={"name": "other"})).json()
        first, second = await mint(c, room), await mint(c, room)
        elsewhere = await mint(c, other)
        a = await join(node.ws_url, first["token"])
        b = await join(node.ws_url, second["token"])
        o = await join(node.ws_url, elsewhere["token"])
        key = {"X-Room-Key": room["room_key"]}
        r = await c.delete(f"/api/rooms/{room['id']}/tokens", headers=key)
        assert r.status_code == 200, r.text
        assert r.json()["sessions_closed"] == 2 and r.json()["not_before"] > 0
        for client in (a, b):
            code, reason, _ = await closed_with(client.ws)
            assert (code, reason) == (CloseCode.BAD_TOKEN, "token revoked (room-wide)")
        await asyncio.wait_for(await o.ws.ping(), 5)  # another room's member stays
        await o.ws.close()
        # the room's invite from creation is revoked too; a new invite works
        r = await c.post(f"/api/rooms/{room['id']}/tokens", json={"invite": room["invite_token"]})
        assert (r.status_code, r.json()["error"]["code"]) == (403, "invite_revoked")
        inv = (await c.post(f"/api/rooms/{room['id']}/invites", headers=key)).json()
        r = await c.post(f"/api/rooms/{room['id']}/tokens", json={"invite": inv["invite_token"]})
        assert r.status_code == 201, r.text
        # a token minted right after the revocation (same second) joins
        await (await join(node.ws_url, r.json()["token"])).ws.close()
        code, why = await refusal(node.ws_url, first["token"])
        assert code == CloseCode.BAD_TOKEN and "revoked" in why
        # revoking the invite itself by its jti stops it minting
        r = await c.delete(
            f"/api/rooms/{room['id']}/tokens/{inv['jti']}", headers={"X-Room-Key": room["room_key"]}
        )
        assert r.status_code == 200
        r = await c.post(f"/api/rooms/{room['id']}/tokens", json={"invite": inv["invite_token"]})
        assert (r.status_code, r.json()["error"]["code"]) == (403, "invite_revoked")


async def test_revocation_survives_a_restart(server_factory: Any, tmp_path: Path) -> None:
    data = tmp_path / "persist"
    first = server_factory(data_dir=data, secret=SECRET)
    async with httpx.AsyncClient(base_url=first.url, timeout=60) as c:
        room = (await c.post("/api/rooms", json={"name": "persist"})).json()
        tok = await mint(c, room)
        r = await c.delete(
            f"/api/rooms/{room['id']}/tokens/{tok['jti']}", headers={"X-Room-Key": room["room_key"]}
        )
        assert r.status_code == 200
    first.stop()
    second = server_factory(data_dir=data, secret=SECRET)
    assert await refusal(second.ws_url, tok["token"]) == (CloseCode.BAD_TOKEN, "token revoked")


async def test_a_revocation_on_one_node_closes_the_session_on_another(
    server_factory: Any, tmp_path: Path
) -> None:
    """Two nodes on one database (SQLite file, WAL): revoke on A, B closes its session
    within its poll interval and refuses the token after."""
    db = f"sqlite+aiosqlite:///{tmp_path / 'shared.db'}"
    common = {"secret": SECRET, "database_url": db, "revocation_poll_s": 0.2}
    a = server_factory(data_dir=tmp_path / "a", **common)
    b = server_factory(data_dir=tmp_path / "b", **common)
    async with httpx.AsyncClient(base_url=a.url, timeout=60) as c:
        room = (await c.post("/api/rooms", json={"name": "two nodes"})).json()
        tok = await mint(c, room)
        on_b = await join(b.ws_url, tok["token"])
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        r = await c.delete(
            f"/api/rooms/{room['id']}/tokens/{tok['jti']}", headers={"X-Room-Key": room["room_key"]}
        )
        assert r.status_code == 200 and r.json()["sessions_closed"] == 0  # none on A
    code, reason, _ = await closed_with(on_b.ws, timeout=5)
    assert (code, reason) == (CloseCode.BAD_TOKEN, "token revoked")
    assert loop.time() - t0 < 3.0
    assert await refusal(b.ws_url, tok["token"]) == (CloseCode.BAD_TOKEN, "token revoked")
