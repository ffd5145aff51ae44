"""The supervised pub/sub connection, in process against a real redis-server: a channel a
room wants while the connection's subscribe is on its way (after a Redis restart, a node
takes or loses a room's lease in that window) is subscribed too. A clean-clone run of
test_redis_restart met the miss: the new owner never heard its followers' uplinks, and
their members waited on it for good."""

from __future__ import annotations

import asyncio
from typing import Any

from cluster_helpers import SECRET, RedisServer

from mien_server.cluster import DOWN, Node
from mien_server.settings import Settings


class Room:
    """What the subscriber hands a down message to (a ClusterRoom's one method here)."""

    id = "r"

    def __init__(self) -> None:
        self.got: list[bytes] = []

    def on_down(self, data: bytes) -> None:
        self.got.append(data)


async def test_a_channel_wanted_while_subscribing_is_subscribed(redis_server: RedisServer) -> None:
    s = Settings(secret=SECRET, redis_url=redis_server.url, node_name="t")
    node = Node(s, redis_server.url, "t")
    early, late = Room(), Room()
    node.want(b"chan:early", early, DOWN)  # type: ignore[arg-type]
    real = node.redis.pubsub

    def pubsub(**kw: Any) -> Any:
        ps = real(**kw)
        subscribe = ps.subscribe

        async def racing(*channels: Any) -> Any:
            if b"chan:late" not in node.channels:  # the first subscribe: a room wants more
                node.want(b"chan:late", late, DOWN)  # type: ignore[arg-type]
            return await subscribe(*channels)

        ps.subscribe = racing
        return ps

    node.redis.pubsub = pubsub
    await node.start()
    try:
        await asyncio.wait_for(node.connected.wait(), 5)
        for _ in range(100):  # both delivered: each channel is subscribed
            await node.redis.publish("chan:early", b"e")
            await node.redis.publish("chan:late", b"l")
            await asyncio.sleep(0.02)
            if early.got and late.got:
                break
        assert early.got, "the channel wanted before the connection was not subscribed"
        assert late.got, "the channel wanted while subscribing was not subscribed"
        assert set(early.got) == {b"e"} and set(late.got) == {b"l"}
    finally:
        await node.stop()
