"""Deleting an avatar ends its live session (issue 14, finding 7): the connection that
drives it gets an error message and close 4404 with a reason, the room announces the
leave to the other members, and a newcomer's Roster no longer lists it."""

from __future__ import annotations

import asyncio
import json
from typing import TYPE_CHECKING, Any

import httpx
from realtime_helpers import join, rest_join_token
from test_rest_avatars import bundle_files
from websockets.exceptions import ConnectionClosed

from mien_protocol.codec import decode_control
from mien_protocol.errors import CloseCode
from mien_protocol.messages import Roster, RosterUpdate

if TYPE_CHECKING:
    from conftest import LiveServer


async def _left_slots(ws: Any, timeout: float) -> set[int]:
    """Read the viewer's messages until a roster message says some slot left."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while loop.time() < deadline:
        raw = await asyncio.wait_for(ws.recv(), deadline - loop.time())
        if isinstance(raw, str):
            msg = decode_control(raw)
            if isinstance(msg, RosterUpdate) and msg.left:
                return set(msg.left)
            if isinstance(msg, Roster):
                return {-1}  # a whole roster; the caller checks its members
    return set()


def test_delete_closes_the_driving_session_and_the_room_sees_it_leave(
    live_server: LiveServer, astronaut_bundle: dict[str, bytes]
) -> None:
    with live_server.client() as c:
        driven, other = (
            c.post("/api/avatars/bundle", files=bundle_files(astronaut_bundle), data={"name": n})
            for n in ("doomed", "stays")
        )
        assert driven.status_code == other.status_code == 201
        doomed, stays = driven.json(), other.json()
        room = c.post("/api/rooms", json={"name": "deletion"}).json()
        driver_token = rest_join_token(c, room, doomed)
        viewer_token = rest_join_token(c, room, stays)
        watcher_token = rest_join_token(c, room)

    async def scenario() -> None:
        driver = await join(live_server.ws_url, driver_token)
        viewer = await join(live_server.ws_url, viewer_token)
        slot = {m.avatar_id: m.slot for m in viewer.roster.members}[doomed["id"]]
        async with httpx.AsyncClient(base_url=live_server.url) as c:
            r = await c.delete(
                f"/api/avatars/{doomed['id']}",
                headers={"Authorization": f"Bearer {doomed['owner_token']}"},
            )
            assert r.status_code == 204, r.text
        # the driver: an error message naming the code, then the close frame
        error = None
        try:
            while True:
                raw = await asyncio.wait_for(driver.ws.recv(), 5)
                if isinstance(raw, str) and json.loads(raw).get("type") == "error":
                    error = json.loads(raw)
        except ConnectionClosed:
            pass
        assert error is not None and error["code"] == CloseCode.AVATAR_DELETED
        assert driver.ws.close_code == CloseCode.AVATAR_DELETED
        assert driver.ws.close_reason == f"avatar {doomed['id']} was deleted"
        # the other member: the doomed avatar's slot leaves
        assert slot in await _left_slots(viewer.ws, 5)
        # a newcomer sees only the avatar that stays
        late = await join(live_server.ws_url, watcher_token)
        assert [m.avatar_id for m in late.roster.members] == [stays["id"]]
        for ws in (viewer.ws, late.ws):
            await ws.close()

    asyncio.run(scenario())
    with live_server.client() as c:
        assert c.get(f"/api/avatars/{doomed['id']}").status_code == 404
        assert c.get(f"/api/avatars/{stays['id']}").status_code == 200
