"""v4 Latency reports in a cluster: three real ``mien serve`` nodes on a redis-server of
the test's own, one v4 member per node, each driving one avatar. Every member, on the
owner and on the followers, must be told every driving slot's round trip (the drivers on
the other nodes included), as a member of a one-node room is; a member that joins later,
on a follower, gets the whole report first, and once a follower's driver leaves, its slot
is in no report. On the old code the owner reported only its
own connections and the followers' members never got a report."""

from __future__ import annotations

import asyncio
import itertools
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from cluster_helpers import (
    SECRET,
    Member,
    NodeProcess,
    RedisServer,
    cluster_of_three,
    in_sync,
    report,
    wait_until,
)
from test_cluster_faults import owner_of, stop_all

from mien_loadtest.setup import Room, seed_store
from mien_protocol.codec import decode_control
from mien_protocol.messages import Latency, Roster, RosterUpdate
from mien_server import auth

COVER_S = 6.0  # the brief's "~5 s": two report passes (2 s each) and the frame pacing


@pytest.fixture(scope="module")
def rooms(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Room]]:
    """The store: one room of six avatars (a token each)."""
    data = tmp_path_factory.mktemp("cluster-latency")
    return data, asyncio.run(seed_store(data, SECRET, 1, 6, 6, 255))


@pytest.fixture(scope="module")
def cluster(
    rooms: tuple[Path, list[Room]], tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[RedisServer, list[NodeProcess]]]:
    """Three nodes for the module."""
    with cluster_of_three(rooms[0], tmp_path_factory.mktemp("cluster-latency-nodes")) as c:
        yield c


class LatencyWatcher(Member):
    """A member that keeps its Latency reports as a v4 client does: each merged into what
    it holds (slot -> ms), a slot dropped when the roster says it left."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self.latency: dict[int, int] = {}
        self.reports: list[tuple[float, dict[int, int]]] = []  # (when, the report)

    def _control(self, raw: str) -> None:
        super()._control(raw)  # Roster, RosterUpdate (it ignores a Latency)
        msg = decode_control(raw)
        if isinstance(msg, Latency):
            got = dict(msg.members)
            self.reports.append((time.monotonic(), got))
            self.latency.update(got)
        elif isinstance(msg, RosterUpdate):
            for s in msg.left:
                self.latency.pop(s, None)
        elif isinstance(msg, Roster):
            self.latency = {s: v for s, v in self.latency.items() if s in self.roster}

    def covers(self, slots: set[int]) -> bool:
        return slots <= self.latency.keys()


def latency_report(members: list[LatencyWatcher]) -> str:
    return "\n".join(
        f"{m.name}: slot {m.slot}, holds {dict(sorted(m.latency.items()))}, "
        f"{len(m.reports)} reports"
        for m in members
    )


async def test_every_member_is_told_every_nodes_drivers(
    rooms: tuple[Path, list[Room]], cluster: tuple[RedisServer, list[NodeProcess]]
) -> None:
    redis, nodes = cluster
    room = rooms[1][0]
    members: list[LatencyWatcher] = []
    try:
        for i, node in enumerate(nodes):  # one per node; the first (on a) takes the lease
            m = LatencyWatcher(f"m{i}@{node.name}", node.url, room.tokens[i], room.avatars[i])
            members.append(await m.start())
        since = time.monotonic()
        await wait_until(lambda: in_sync(members, since), 10, why=lambda: report(members, since))
        assert owner_of(redis, room) == "a"
        slots = {m.slot for m in members}
        assert len(slots) == 3 and min(slots) >= 0, slots
        took = await wait_until(
            lambda: all(m.covers(slots) for m in members),
            COVER_S,
            step=0.05,
            why=lambda: latency_report(members),
        )
        print(f"every member holds all three drivers' round trips {took:.2f} s after sync")
        print(latency_report(members))
        for m in members:
            for slot in slots:
                assert 0 <= m.latency[slot] < 1000, (m.name, slot, m.latency)
        # a v4 member joining later on a follower (b): its first report is whole (every
        # driver known), then at most one report every 2 s, as on one node
        late = LatencyWatcher("m3@b", nodes[1].url, room.tokens[3], room.avatars[3])
        members.append(await late.start())
        t0 = time.monotonic()
        await wait_until(
            lambda: late.reports, COVER_S, step=0.05, why=lambda: latency_report(members)
        )
        first = late.reports[0][1]
        print(f"the late member's first report ({time.monotonic() - t0:.2f} s): {first}")
        assert slots <= first.keys(), (slots, first)
        await asyncio.sleep(4.5)  # two more passes
        for m in members:
            times = [t for t, _ in m.reports]
            spacing = [b - a for a, b in itertools.pairwise(times)]
            print(f"{m.name}: {len(times)} reports, least spacing {min(spacing, default=0):.2f} s")
            assert all(s > 1.8 for s in spacing), (m.name, spacing)
        assert late.covers(slots | {late.slot}), latency_report(members)
        # the driver on node c leaves: a v4 watcher (driving nothing) joining on node b
        # after the next passes is told exactly the slots still driven, node c's gone
        gone = members.pop(2)
        await gone.stop()
        await asyncio.sleep(2.5)
        token = auth.sign(SECRET, "join", room.id, [], ttl_s=600.0)
        watcher = LatencyWatcher("w@b", nodes[1].url, token, "")
        members.append(await watcher.start())
        await wait_until(
            lambda: watcher.reports, COVER_S, step=0.05, why=lambda: latency_report(members)
        )
        live = {m.slot for m in members if m is not watcher}
        assert watcher.slot == -1 and gone.slot not in live, (watcher.slot, live)
        assert watcher.reports[0][1].keys() == live, (watcher.reports[0][1], live)
    finally:
        await stop_all(members)
