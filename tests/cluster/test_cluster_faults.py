"""Rooms across nodes, under faults: three real ``mien serve`` nodes on a redis-server the
test owns, six real websocket members (two per node, protocol v4, v3 and v2 mixed), each
driving its avatar at 30 Hz with a counter in its gaze. "In sync" means every member holds
of every other a value sent after the fault (so the state they see is current, not
frozen); every member also checks epoch and seq as a client does (no stale owner's frame,
no skipped frame). Each test measures its recovery and asserts the bound."""

from __future__ import annotations

import asyncio
import itertools
import os
import signal
import time

import pytest
from cluster_helpers import Member, NodeProcess, RedisServer, in_sync, report, wait_until
from conftest import SMALL_MAX, Seeded

from mien_loadtest.setup import Room
from mien_protocol.errors import CloseCode

VERSIONS = (4, 3, 2, 4, 2, 4)  # member i: node i % 3, this protocol version
SYNC_BOUND_S = 3.0  # the bound for every recovery


async def members_on(room: Room, nodes: list[NodeProcess], heavy: bool = False) -> list[Member]:
    out = []
    for i, (avatar, tok) in enumerate(zip(room.avatars, room.tokens, strict=True)):
        node = nodes[i % len(nodes)]
        m = Member(f"m{i}@{node.name}", node.url, tok, avatar, VERSIONS[i], heavy=heavy)
        out.append(await m.start())
    since = time.monotonic()
    await wait_until(lambda: in_sync(out, since), 10)
    return out


def owner_of(redis: RedisServer, room: Room) -> str:
    value = redis.command("GET", f"mien:{{{room.id}}}:lease")
    assert value, "no node holds the room's lease"
    return str(value).split()[0]


def max_gap(m: Member, t0: float, t1: float) -> float:
    times = [t for t in m.frames if t0 <= t <= t1]
    if len(times) < 2:
        return t1 - t0
    return max(b - a for a, b in itertools.pairwise(times))


async def stop_all(members: list[Member]) -> None:
    await asyncio.gather(*(m.stop() for m in members))


def at_a_follower(
    redis: RedisServer, room: Room, nodes: list[NodeProcess], members: list[Member]
) -> tuple[NodeProcess, list[Member], list[Member]]:
    """A node that does not own the room, the members on it, and the others."""
    owner = owner_of(redis, room)
    node = next(n for n in nodes if n.name != owner)
    return (
        node,
        [m for m in members if m.url == node.url],
        [m for m in members if m.url != node.url],
    )


def clean(members: list[Member]) -> None:
    for m in members:
        assert m.stale == 0, f"{m.name} applied {m.stale} frames of a stale epoch"
        assert m.gaps == 0, f"{m.name} saw {m.gaps} skipped frames"


async def test_kill_a_follower(seeded: Seeded, redis_server: RedisServer, nodes: list[NodeProcess]):
    room = seeded.room()
    members = await members_on(room, nodes)
    try:
        victim, gone, rest = at_a_follower(redis_server, room, nodes, members)
        await asyncio.sleep(1.0)
        before = time.monotonic()
        rate_before = min(m.rate(before - 1.0, before) for m in rest)
        victim.kill()
        t0 = time.monotonic()

        def left() -> bool:
            return all(not m.holds(g.avatar) for m in rest for g in gone)

        took = await wait_until(lambda: left() and in_sync(rest, t0), SYNC_BOUND_S + 2)
        await asyncio.sleep(max(0.0, t0 + 2.0 - time.monotonic()))
        rate_after = min(m.rate(t0, t0 + 2.0) for m in rest)
        print(f"follower kill: its members left in {took:.2f} s; "
              f"frame rate {rate_before:.0f} -> {rate_after:.0f} /s")  # fmt: skip
        assert took <= SYNC_BOUND_S
        # the others kept their frames (no stall while the dead node's members went): at
        # least half a tick rate (frames follow changes; four drivers change less than six)
        assert rate_after >= 0.5 * min(rate_before, 30.0)
        # and no long gap: under 1 s (a clean-clone run under -n 3 saw one over 0.5 s; a
        # stall while the dead node's members went would last until they left, 1-3 s)
        gaps = [round(max_gap(m, t0, t0 + 2.0), 2) for m in rest]
        assert max(gaps) < 1.0, gaps
        clean(rest)
    finally:
        await stop_all(members)


async def test_kill_the_owner(seeded: Seeded, redis_server: RedisServer, nodes: list[NodeProcess]):
    room = seeded.room()
    members = await members_on(room, nodes)
    try:
        owner = owner_of(redis_server, room)
        victim = next(n for n in nodes if n.name == owner)
        rest = [m for m in members if m.url != victim.url]
        gone = [m for m in members if m.url == victim.url]
        epochs = {m.epoch for m in rest}
        assert len(epochs) == 1
        victim.kill()
        t0 = time.monotonic()

        def recovered() -> bool:
            return in_sync(rest, t0) and all(not m.holds(g.avatar) for m in rest for g in gone)

        took = await wait_until(recovered, SYNC_BOUND_S + 3, why=lambda: report(rest, t0))
        new_owner = owner_of(redis_server, room)
        print(f"owner kill: {owner} -> {new_owner}, members in sync after {took:.2f} s")
        assert new_owner != owner
        assert took <= SYNC_BOUND_S
        # a new epoch, from a Snapshot every member got after the kill
        assert all(m.epoch not in epochs for m in rest)
        assert all(any(t > t0 for t, _ in m.snapshots) for m in rest)
        clean(rest)
    finally:
        await stop_all(members)


async def test_redis_restart(seeded: Seeded, redis_server: RedisServer, nodes: list[NodeProcess]):
    room = seeded.room()
    members = await members_on(room, nodes)
    try:
        await asyncio.to_thread(redis_server.shutdown)
        await asyncio.sleep(0.5)
        await asyncio.to_thread(redis_server.start)
        t0 = time.monotonic()
        took = await wait_until(
            lambda: in_sync(members, t0), SYNC_BOUND_S + 3, why=lambda: report(members, t0)
        )
        print(f"redis restart: members in sync {took:.2f} s after Redis was back")
        assert took <= SYNC_BOUND_S
        assert owner_of(redis_server, room) in {"a", "b", "c"}  # the lease was rewritten
        # presence rewritten: the room's set holds all six members again
        key = f"mien:{{{room.id}}}:members"
        await wait_until(lambda: redis_server.command("ZCARD", key) == 6, 2)
        clean(members)
    finally:
        await stop_all(members)


@pytest.mark.parametrize("stall", ["pause", "sleep"])
async def test_redis_stalls(
    seeded: Seeded, redis_server: RedisServer, nodes: list[NodeProcess], stall: str
):
    room = seeded.room()
    members = await members_on(room, nodes)
    try:
        t0 = time.monotonic()
        if stall == "pause":
            redis_server.command("CLIENT", "PAUSE", "2000", "WRITE")
            await asyncio.sleep(2.0)
        else:
            await asyncio.to_thread(redis_server.command, "DEBUG", "SLEEP", "2")
        t1 = time.monotonic()
        took = await wait_until(lambda: in_sync(members, t1), SYNC_BOUND_S)
        await asyncio.sleep(0.5)
        # no backlog: what was held back is not replayed, frames come at their rate
        burst = max(sum(1 for t in m.frames if t1 <= t < t1 + 0.25) for m in members)
        print(f"redis {stall}: in sync {took:.2f} s after it ended; "
              f"at most {burst} frames in the first 0.25 s")  # fmt: skip
        assert burst <= 30  # 90 frames/s at most; a 2 s backlog would be ~60 at once
        assert took <= 1.5
        assert t1 - t0 >= 1.9
        clean(members)
    finally:
        await stop_all(members)


async def test_slow_subscriber_is_dropped_and_recovers(
    seeded: Seeded, redis_server: RedisServer, nodes: list[NodeProcess]
):
    room = seeded.room()
    members = await members_on(room, nodes)
    try:
        redis_server.command("CONFIG", "SET", "client-output-buffer-limit", "pubsub 32kb 16kb 1")
        slow, _, _ = at_a_follower(redis_server, room, nodes, members)
        os.kill(slow.proc.pid, signal.SIGSTOP)  # it reads nothing while messages pile up
        try:
            # past what the sockets' buffers hold: Redis's output buffer for it passes 32 kB
            junk = "x" * 65536
            for _ in range(64):
                redis_server.command("PUBLISH", f"mien:node:{slow.name}", junk)
            await asyncio.sleep(0.3)
        finally:
            os.kill(slow.proc.pid, signal.SIGCONT)
        t0 = time.monotonic()
        took = await wait_until(lambda: in_sync(members, t0), SYNC_BOUND_S + 3)
        log = slow.log.read_text()
        print(f"slow subscriber: dropped by Redis, members in sync {took:.2f} s after it ran")
        assert "pub/sub lost" in log and "pub/sub reconnected" in log, log[-2000:]
        assert took <= SYNC_BOUND_S
        clean(members)
    finally:
        await stop_all(members)


async def test_a_paused_follower_comes_back(
    seeded: Seeded, redis_server: RedisServer, nodes: list[NodeProcess]
):
    """A follower stops past the presence TTL (SIGSTOP: a stalled process, a long GC, a
    machine swapping; the case a clean-clone run met after a Redis restart, when a
    node's first heartbeat came late): the owner drops its members as gone. When it runs
    again nothing was lost on its pub/sub connection, so only the owner can tell it: its
    members are registered again and everyone sees them move within the bound."""
    room = seeded.room()
    members = await members_on(room, nodes)
    try:
        paused, ours, rest = at_a_follower(redis_server, room, nodes, members)
        os.kill(paused.proc.pid, signal.SIGSTOP)
        try:
            # past the 1.5 s presence TTL and the owner's grace: the others see them leave
            await wait_until(
                lambda: all(not m.holds(g.avatar) for m in rest for g in ours), 6, step=0.05
            )
        finally:
            os.kill(paused.proc.pid, signal.SIGCONT)
        t0 = time.monotonic()
        took = await wait_until(
            lambda: in_sync(members, t0), SYNC_BOUND_S + 3, why=lambda: report(members, t0)
        )
        print(f"paused follower: its members dropped, back in sync {took:.2f} s after it ran")
        assert took <= SYNC_BOUND_S
        assert all(m.closed is None for m in members)
        key = f"mien:{{{room.id}}}:members"
        await wait_until(lambda: redis_server.command("ZCARD", key) == 6, 2)
    finally:
        await stop_all(members)


async def test_room_full_counts_every_node(seeded: Seeded, nodes: list[NodeProcess]):
    room = seeded.small
    members = []
    try:
        for i in range(SMALL_MAX):
            members.append(
                await Member(f"s{i}", nodes[i].url, room.tokens[i], room.avatars[i]).start()
            )
        extra = Member("extra", nodes[1].url, room.tokens[SMALL_MAX], room.avatars[SMALL_MAX])
        with pytest.raises(RuntimeError, match="closed"):
            await extra.start(timeout=5)
        await extra.stop()
        assert extra.closed == CloseCode.ROOM_FULL
        assert all(m.closed is None for m in members)
    finally:
        await stop_all(members)


async def test_a_paused_owner_is_fenced(
    seeded: Seeded, redis_server: RedisServer, nodes: list[NodeProcess]
):
    """The owner stops past its lease (SIGSTOP): another node takes the room; when the old
    owner runs again, its lease-fenced publishes are refused, it follows the new owner,
    and no member anywhere applies a frame of the old ownership after the new one's."""
    room = seeded.room()
    members = await members_on(room, nodes)
    try:
        owner = owner_of(redis_server, room)
        old = next(n for n in nodes if n.name == owner)
        os.kill(old.proc.pid, signal.SIGSTOP)
        try:
            await asyncio.sleep(3.5)  # past the 2 s lease
            assert owner_of(redis_server, room) != owner
        finally:
            os.kill(old.proc.pid, signal.SIGCONT)
        t0 = time.monotonic()
        took = await wait_until(
            lambda: in_sync(members, t0), SYNC_BOUND_S + 3, why=lambda: report(members, t0)
        )
        print(f"paused owner: {owner} -> {owner_of(redis_server, room)}; all six in sync "
              f"{took:.2f} s after it ran again")  # fmt: skip
        assert took <= SYNC_BOUND_S
        assert len({m.epoch for m in members}) == 1
        clean(members)
    finally:
        await stop_all(members)
