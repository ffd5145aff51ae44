"""Fixtures for the cluster tests: one seeded SQLite store per module (rooms of six
avatars, join tokens signed with the nodes' secret), a redis-server of the test's own
per test, and three ``mien serve`` nodes on it."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from cluster_helpers import SECRET, NodeProcess, RedisServer, free_port, start_nodes

from mien_loadtest.setup import Room, seed_store
from mien_server import auth
from mien_server.settings import Settings
from mien_server.store import Store

ROOMS = 9  # one per test that needs a room of its own
SMALL_MAX = 3  # members of the small room (the room-full test)


@dataclass
class Seeded:
    data: Path
    rooms: list[Room]
    small: Room  # max SMALL_MAX members, the same avatars
    used: int = 0

    def room(self) -> Room:
        room = self.rooms[self.used]
        self.used += 1
        return room


async def _seed(data: Path) -> Seeded:
    rooms = await seed_store(data, SECRET, ROOMS, 6, 6, 255)
    store = Store(Settings(data_dir=data, secret=SECRET).db_url())
    await store.open()
    try:
        rec, _ = await store.create_room("small", SMALL_MAX)
    finally:
        await store.close()
    avatars = rooms[0].avatars
    tokens = tuple(auth.sign(SECRET, "join", rec.id, [a], ttl_s=3600.0) for a in avatars)
    return Seeded(data, rooms, Room(rec.id, avatars, tokens))


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Seeded:
    return asyncio.run(_seed(tmp_path_factory.mktemp("cluster-data")))


@pytest.fixture
def redis_server(tmp_path: Path) -> Iterator[RedisServer]:
    server = RedisServer(free_port(), tmp_path).start()
    yield server
    server.stop()


@pytest.fixture
def nodes(seeded: Seeded, redis_server: RedisServer, tmp_path: Path) -> Iterator[list[NodeProcess]]:
    started = start_nodes(["a", "b", "c"], seeded.data, redis_server.url, tmp_path)
    yield started
    for n in started:
        n.stop()
