"""What a clustered room costs Redis a tick: three real ``mien serve`` nodes on a
redis-server of the test's own, six members (two per node) driving at 30 Hz. The owner
sends one frame a tick, each one Redis publish, whatever the node count (issue 13: one
publish per room per tick); each follower adds one uplink a tick. Counted from Redis's
side: a subscriber of the room's down channel, and ``INFO commandstats``."""

from __future__ import annotations

import asyncio
import threading
import time

import redis
from cluster_helpers import NodeProcess, RedisServer
from conftest import Seeded
from test_cluster_faults import members_on, stop_all

TICK_HZ = 30.0  # the nodes' tick_hz (the default)
WINDOW_S = 3.0


def publishes(r: RedisServer) -> int:
    """PUBLISH calls so far, those inside scripts too (cmdstat_publish)."""
    for line in str(r.command("INFO", "commandstats")).splitlines():
        if line.startswith("cmdstat_publish:"):
            return int(line.split("calls=")[1].split(",")[0])
    return 0


async def test_a_clustered_room_publishes_one_frame_a_tick(
    seeded: Seeded, redis_server: RedisServer, nodes: list[NodeProcess]
) -> None:
    room = seeded.room()
    members = await members_on(room, nodes)
    down: list[float] = []
    stop = threading.Event()
    client = redis.Redis.from_url(redis_server.url)
    sub = client.pubsub()
    sub.subscribe(f"mien:{{{room.id}}}:down")

    def listen() -> None:
        while not stop.is_set():
            msg = sub.get_message(timeout=0.1)
            if msg is not None and msg["type"] == "message":
                down.append(time.monotonic())

    reader = threading.Thread(target=listen, daemon=True)
    reader.start()
    try:
        await asyncio.sleep(1.0)  # the subscription is in; members drive meanwhile
        p0, t0 = publishes(redis_server), time.monotonic()
        await asyncio.sleep(WINDOW_S)
        p1, t1 = publishes(redis_server), time.monotonic()
        frames = [t for t in down if t0 <= t <= t1]
        per_s = len(frames) / (t1 - t0)
        pub_per_tick = (p1 - p0) / (t1 - t0) / TICK_HZ
        print(f"down channel {per_s:.1f} messages/s; {pub_per_tick:.2f} publishes a tick")
        # every member drives at 30 Hz: a frame a tick, no more (90 a second before)
        assert 0.8 * TICK_HZ <= per_s <= TICK_HZ * 1.05, per_s
        # the frame and one uplink from each of the two followers
        assert pub_per_tick <= 3.1, pub_per_tick
        # and members still get every frame (the owner's and the followers' alike)
        for m in members:
            got = sum(1 for t in m.frames if t0 <= t <= t1) / (t1 - t0)
            assert got >= 0.8 * TICK_HZ, (m.name, got)
    finally:
        stop.set()
        reader.join(2)
        sub.close()
        client.close()
        await stop_all(members)
