"""The client epoch across a takeover, in process: a follower that becomes the owner
never goes on under the epoch its members hold. A follower's own Room does not run the
owner's frames, so only the epoch it read in the owner's messages can say which one
that is (a clean-clone run of test_kill_the_owner once saw a member keep it)."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from cluster_helpers import SECRET, RedisServer

from mien_server.cluster import encode_down
from mien_server.directory import RoomInfo
from mien_server.realtime import Realtime, RoomRuntime
from mien_server.settings import Settings


class Directory:
    """The one room, in memory (the store is not what this test is about)."""

    def __init__(self, rooms: dict[str, RoomInfo]) -> None:
        self.rooms = rooms

    async def room(self, room_id: str) -> RoomInfo | None:
        return self.rooms.get(room_id)

    async def avatar(self, avatar_id: str) -> None:
        return None

    async def put_manifest(self, avatar_id: str, assets: dict[str, str]) -> None:
        return None

    async def token_refusal(self, room_id: str, jti: str, issued_at: float) -> None:
        return None

    async def revocations_since(self, cursor: int | None) -> tuple[int, list[Any]]:
        return 0, []


TAKEOVERS = 400  # with the stale local epoch excluded instead, ~96 % of runs hit one


async def test_a_takeover_never_goes_on_under_the_epoch_the_members_hold(
    redis_server: RedisServer,
) -> None:
    s = Settings(secret=SECRET, host="127.0.0.1", port=0, redis_url=redis_server.url, node_name="t")
    info = RoomInfo("r0", "room 0", 255, "sha256-lib1")
    rt = Realtime(s, Directory({info.id: info}), secret=SECRET)
    await rt.start()
    try:
        rr = RoomRuntime(rt, info, 5)
        cr = rr.link
        assert cr is not None
        token = 7
        for i in range(TAKEOVERS):
            held = 1 + (i * 37) % 127  # the epoch the previous owner's frames carried
            if held == rr.room.epoch:
                held = held % 127 + 1
            cr.become_follower()
            token += 1
            cr.on_down(encode_down(token, 1, held, 0, 0.033, [], {}))
            cr.become_owner()
            assert rr.room.epoch != held, f"takeover {i}: the new owner kept epoch {held}"
        await asyncio.sleep(0)
    finally:
        await rt.stop()


@pytest.fixture(autouse=True)
def _quiet(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("ERROR", "mien_server.cluster")
