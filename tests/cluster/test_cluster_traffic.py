"""Rooms across nodes, what they cost: three real ``mien serve`` nodes on a redis-server of
the test's own, a room of up to 48 members.

- A burst of joins on the followers sends each Roster through Redis once per message (its
  base, and each joiner's driven slots beside it), not once per joiner: the bytes into
  Redis stay a few Rosters, where one Roster per joiner was O(N^2) for a room filling up.
- An avatar deleted through any node ends its session on the node that holds it (close
  4404), and every other member sees it leave.
- A saved UV set or a replaced image, through any node, reaches every member as the
  avatar's new asset URLs (the owner node announces it).
- Protocol v5: a member on a follower gets each avatar's manifest URL from the owner's
  Rosters, and the manifest serves from its own node (the asset map a v4 member of the
  same room gets inline), before and after an edit made through a third node.
- A member on a follower that stops reading is skipped and resynced on its own, as on one
  node: the other members of that node keep every frame and get no Snapshot (a follower
  used to re-register all its members each second while any one of them lagged)."""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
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
from test_cluster_faults import max_gap, owner_of, stop_all

from mien_loadtest.bots import _connect, _read_frame
from mien_loadtest.setup import Room, seed_store
from mien_loadtest.wire import client_frame
from mien_protocol.codec import decode_control, encode_control
from mien_protocol.messages import Hello, Roster, RosterUpdate

ROOM_SIZE = 48
# every member comes from 127.0.0.1; the operator's key deletes avatars
LIMITS = {"max_connections_per_client": "1000"}


@pytest.fixture(scope="module")
def rooms(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Room], dict[str, str]]:
    """The store: two rooms of ROOM_SIZE avatars, and five more avatars (name -> id and
    owner token, as "id token") for the delete, edit and manifest tests."""
    data = tmp_path_factory.mktemp("cluster-traffic")
    return (data, *asyncio.run(_seed(data)))


async def _seed(data: Path) -> tuple[list[Room], dict[str, str]]:
    from mien_client.bot import synthetic_photo
    from mien_face.fit import fit_photo
    from mien_server.routers import images
    from mien_server.settings import Settings
    from mien_server.store import Store

    seeded = await seed_store(data, SECRET, 2, ROOM_SIZE, ROOM_SIZE, 255)
    png, pupils, closed = synthetic_photo(1)
    bundle = await asyncio.to_thread(fit_photo, png, pupils, eyes_closed=closed, name="extra")
    fitted = await asyncio.to_thread(images.fitted, bundle)
    store = Store(Settings(data_dir=data, secret=SECRET).db_url())
    await store.open()
    extra = {}
    try:
        for name in ("victim", "edited", "manifested", "unannounced", "held"):
            rec, owner_token = await store.create_avatar(
                name,
                fitted.files,
                uvset=fitted.uvset,
                meta=fitted.meta,
                texture_size=fitted.texture_size,
            )
            extra[name] = f"{rec.id} {owner_token}"
    finally:
        await store.close()
    return seeded, extra


@pytest.fixture(scope="module")
def cluster(
    rooms: tuple[Path, list[Room], dict[str, str]], tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[RedisServer, list[NodeProcess]]]:
    """Three nodes for the module (each test its own room, or avatars no other uses)."""
    with cluster_of_three(
        rooms[0], tmp_path_factory.mktemp("cluster-traffic-nodes"), **LIMITS
    ) as c:
        yield c


def bytes_in(redis: RedisServer) -> int:
    for line in str(redis.command("INFO", "stats")).splitlines():
        if line.startswith("total_net_input_bytes:"):
            return int(line.split(":")[1])
    raise AssertionError("no total_net_input_bytes in INFO")


# The join-burst test counts Rosters through Redis in v4's, whose entries carry every
# asset URL (~1 kB each): v5's manifests make a Roster small beside the other traffic
ROSTER_VERSION = 4


def raw_join(url: str, token: str) -> socket.socket:
    """A bare websocket member (mien_loadtest's): joined, holding its Snapshot."""
    host, port = url.split("//")[1].split(":")
    cfg = {"host": host, "port": int(port), "path": "/ws", "target": "mien"}
    sock, _, _ = _connect(cfg, {"token": token, "version": ROSTER_VERSION})
    return sock


def roster_bytes(url: str, token: str) -> int:
    """The size of the Roster a member joining now gets (the room as it is)."""
    host, port = url.split("//")[1].split(":")
    sock = socket.create_connection((host, int(port)), timeout=10)
    try:
        sock.sendall(
            f"GET /ws?token={token} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        buf = bytearray()
        while b"\r\n\r\n" not in buf:
            buf += sock.recv(4096)
        buf = bytearray(bytes(buf).partition(b"\r\n\r\n")[2])
        hello = encode_control(Hello(ROSTER_VERSION, token))
        sock.sendall(client_frame(hello.encode(), text=True))
        while True:
            op, payload = _read_frame(sock, buf)
            if op == 0x1 and payload.startswith(b'{"type":"roster"'):
                return len(payload)
    finally:
        sock.close()


async def test_a_join_burst_sends_each_roster_once(
    rooms: tuple[Path, list[Room], dict[str, str]], cluster: tuple[RedisServer, list[NodeProcess]]
) -> None:
    redis, nodes = cluster
    room = rooms[1][0]
    # the owner: the node of the first member
    first = await Member("m0@a", nodes[0].url, room.tokens[0], room.avatars[0]).start()
    try:
        assert owner_of(redis, room) == "a"
        followers = nodes[1:]
        joiners = list(range(1, ROOM_SIZE - 1))  # all but the last (measured below)
        before = bytes_in(redis)
        with ThreadPoolExecutor(len(joiners)) as pool:
            socks = list(
                pool.map(lambda i: raw_join(followers[i % 2].url, room.tokens[i]), joiners)
            )
        try:
            await asyncio.sleep(0.5)  # the last Rosters and Snapshots out
            into_redis = bytes_in(redis) - before
            full = roster_bytes(followers[0].url, room.tokens[ROOM_SIZE - 1])
        finally:
            for s in socks:
                s.close()
        print(
            f"{len(joiners)} joins on the followers: {into_redis / 1000:.1f} kB into Redis, "
            f"a whole Roster is {full / 1000:.1f} kB"
        )
        # one Roster per joiner is about len(joiners) / 2 = 23 whole Rosters (the room fills)
        assert into_redis < 12 * full, (into_redis, full)
    finally:
        await first.stop()


async def test_a_stalled_reader_on_a_follower_costs_its_neighbours_nothing(
    rooms: tuple[Path, list[Room], dict[str, str]], cluster: tuple[RedisServer, list[NodeProcess]]
) -> None:
    redis, nodes = cluster
    room = rooms[1][1]
    members: list[Member] = []
    for i in range(6):  # two per node, heavy frames (40 weights each) to fill a socket soon
        node = nodes[i % 3]
        m = Member(f"m{i}@{node.name}", node.url, room.tokens[i], room.avatars[i], heavy=True)
        members.append(await m.start())
    try:
        since = time.monotonic()
        await wait_until(lambda: in_sync(members, since), 10, why=lambda: report(members, since))
        owner = owner_of(redis, room)
        follower = next(n for n in nodes if n.name != owner)
        # a member on the follower that joins, then reads nothing more (a tiny receive
        # buffer, so its socket fills within a second or two)
        stalled = await asyncio.to_thread(raw_join, follower.url, room.tokens[6])
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        neighbours = [m for m in members if m.url == follower.url]
        snapshots = {m.name: len(m.snapshots) for m in members}
        t0 = time.monotonic()
        await asyncio.sleep(6.0)  # under send_timeout_s (10 s), after which it is dropped
        t1 = time.monotonic()
        stalled.close()
        for m in members:
            gap = max_gap(m, t0, t1)
            got = len(m.snapshots) - snapshots[m.name]
            print(
                f"{m.name}: {m.rate(t0, t1):.1f} frames/s, largest gap {gap * 1000:.0f} ms, "
                f"{got} Snapshots"
            )
            assert got == 0, f"{m.name} was resynced {got} times while another member lagged"
            # (the old code's re-registration cost every neighbour a Snapshot each second:
            # the count above; gaps and rates are loose, the suite runs beside other work,
            # and a clean-clone run under -n 3 saw one 0.44 s scheduling gap)
            assert gap < 1.0, f"{m.name} went {gap:.2f} s without a frame"
            assert m.rate(t0, t1) >= 20
        assert neighbours, "no member on the follower"
        assert all(m.stale == 0 and m.gaps == 0 for m in members)
    finally:
        await stop_all(members)


async def three_with_victim(
    room: Room, first: int, victim_id: str, nodes: list[NodeProcess], prefix: str
) -> list[Member]:
    """Members on nodes a, b, c: avatars ``first`` and ``first + 1`` of ``room``, then the
    victim avatar (a join token of its own) on c; returned once all are in sync."""
    from mien_server import auth

    seats = [(room.avatars[first + k], room.tokens[first + k]) for k in range(2)]
    seats.append((victim_id, auth.sign(SECRET, "join", room.id, [victim_id], ttl_s=600.0)))
    members: list[Member] = []
    try:
        for i, (node, (avatar, token)) in enumerate(zip(nodes, seats, strict=True)):
            member = Member(f"{prefix}{i}@{node.name}", node.url, token, avatar)
            members.append(await member.start())
        since = time.monotonic()
        await wait_until(lambda: in_sync(members, since), 10, why=lambda: report(members, since))
    except BaseException:
        await stop_all(members)
        raise
    return members


async def delete_through_b(
    nodes: list[NodeProcess], victim_id: str, owner_token: str, members: list[Member], bound: float
) -> float:
    """DELETE the victim avatar through node b's REST API; wait (at most ``bound`` s)
    until its session (``members[2]``, on c) ended and the others no longer hold it.
    Returns the seconds from the request."""
    import httpx

    victim, rest = members[2], members[:2]
    t0 = time.monotonic()
    async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{nodes[1].port}") as client:
        r = await client.delete(
            f"/api/avatars/{victim_id}", headers={"Authorization": f"Bearer {owner_token}"}
        )
    assert r.status_code == 204, r.text
    await wait_until(
        lambda: victim.closed is not None and all(not m.holds(victim_id) for m in rest),
        bound,
        why=lambda: report(members, t0),
    )
    return time.monotonic() - t0


async def test_deleting_an_avatar_ends_its_session_on_another_node(
    rooms: tuple[Path, list[Room], dict[str, str]], cluster: tuple[RedisServer, list[NodeProcess]]
) -> None:

    _, nodes = cluster
    room = rooms[1][1]  # avatars 40-41 (the stalled-reader test uses 0-6), and the victim
    victim_id, owner_token = rooms[2]["victim"].split()
    members = await three_with_victim(room, 40, victim_id, nodes, "m")
    try:
        took = await delete_through_b(nodes, victim_id, owner_token, members, 3.0)
        print(f"deleted through b: the session on c ended, and left the room, in {took:.2f} s")
        assert members[2].closed == 4404
    finally:
        await stop_all(members)


async def test_a_deletion_missed_while_cut_off_from_redis_ends_the_session_after(
    rooms: tuple[Path, list[Room], dict[str, str]], cluster: tuple[RedisServer, list[NodeProcess]]
) -> None:
    """Cluster-wide events are at most once: a node cut off from Redis when an avatar is
    deleted elsewhere never hears of it. Once its pub/sub is back it looks again, in the
    store, at every avatar it drives: the deleted one's session ends (4404) and leaves.
    Here the deletion is made in the store alone, so no event is ever sent, and every
    node's pub/sub connection is then cut (CLIENT KILL TYPE pubsub)."""
    from mien_server.settings import Settings
    from mien_server.store import Store

    redis, nodes = cluster
    data, seeded, extra = rooms
    room = seeded[1]  # avatars 44-45 (no other test uses them), and the unannounced victim
    victim_id = extra["unannounced"].split()[0]
    members = await three_with_victim(room, 44, victim_id, nodes, "u")
    try:
        victim, rest = members[2], members[:2]
        store = Store(Settings(data_dir=data, secret=SECRET).db_url())
        await store.open()
        try:
            assert await store.delete_avatar(victim_id)
        finally:
            await store.close()
        await asyncio.sleep(1.0)
        assert victim.closed is None, "nothing told the nodes yet: the session is still on"
        redis.command("CLIENT", "KILL", "TYPE", "pubsub")
        t0 = time.monotonic()
        took = await wait_until(
            lambda: victim.closed is not None and all(not m.holds(victim_id) for m in rest),
            5.0,
            why=lambda: report(members, t0),
        )
        print(f"deleted unannounced: the session ended {took:.2f} s after pub/sub was cut")
        assert victim.closed == 4404
    finally:
        await stop_all(members)


async def test_a_deletion_event_redis_could_not_take_is_sent_when_it_can(
    rooms: tuple[Path, list[Room], dict[str, str]], cluster: tuple[RedisServer, list[NodeProcess]]
) -> None:
    """The node that deletes an avatar cannot publish the event (Redis paused for writes
    past the client's 4 s timeout, ``CLIENT PAUSE 5000 WRITE``) while every other node
    keeps its pub/sub connection, so no reconnect recheck would ever run. The node keeps
    the event and sends it once Redis takes it: the session on the third node ends
    (4404). Before, the event was dropped with a warning and the session stayed on."""

    redis, nodes = cluster
    _, seeded, extra = rooms
    room = seeded[1]  # avatars 46-47 (no other test uses them), and the held victim
    victim_id, owner_token = extra["held"].split()
    members = await three_with_victim(room, 46, victim_id, nodes, "h")
    try:
        redis.command("CLIENT", "PAUSE", "5000", "WRITE")
        took = await delete_through_b(nodes, victim_id, owner_token, members, 12.0)
        print(f"deleted while Redis was paused: the session on c ended {took:.2f} s after")
        assert members[2].closed == 4404
        assert took >= 4.0, "the pause held the event back"
        # and the room goes on for the others once Redis is back
        rest, t1 = members[:2], time.monotonic()
        await wait_until(lambda: in_sync(rest, t1), 5, why=lambda: report(rest, t1))
    finally:
        await stop_all(members)


class AssetWatcher(Member):
    """A member that keeps each avatar's asset URLs from its Rosters and RosterUpdates."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self.assets: dict[str, dict[str, str]] = {}

    def _control(self, raw: str) -> None:
        super()._control(raw)
        msg = decode_control(raw)
        if isinstance(msg, (Roster, RosterUpdate)):
            for m in msg.members:
                self.assets[m.avatar_id] = dict(m.assets)


async def test_edits_through_any_node_reach_every_member(
    rooms: tuple[Path, list[Room], dict[str, str]], cluster: tuple[RedisServer, list[NodeProcess]]
) -> None:
    import io

    import httpx
    from PIL import Image, ImageOps

    from mien_server import auth

    redis, nodes = cluster
    room = rooms[1][0]
    edited, owner_token = rooms[2]["edited"].split()
    token = auth.sign(SECRET, "join", room.id, [edited], ttl_s=600.0)
    seats = [(room.avatars[40], room.tokens[40]), (room.avatars[41], room.tokens[41])]
    seats.append((edited, token))  # driven on node c
    members: list[AssetWatcher] = []
    for i, (node, (avatar, tok)) in enumerate(zip(nodes, seats, strict=True)):
        members.append(await AssetWatcher(f"m{i}@{node.name}", node.url, tok, avatar).start())
    try:
        since = time.monotonic()
        await wait_until(lambda: in_sync(members, since), 10, why=lambda: report(members, since))
        assert owner_of(redis, room) == "a"
        auth_h = {"Authorization": f"Bearer {owner_token}"}
        old = dict(members[0].assets[edited])

        def everyone_has(name: str, url: str) -> bool:
            return all(m.assets.get(edited, {}).get(name) == url for m in members)

        # a saved UV set, through node b (a follower: neither the owner nor the driver's node)
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{nodes[1].port}") as b:
            uv = (await b.get(f"/api/avatars/{edited}/uvset")).json()
            uv["uv"][0] = [0.5, 0.5]
            r = await b.put(f"/api/avatars/{edited}/uvset", json=uv, headers=auth_h)
            assert r.status_code == 200, r.text
            new = (await b.get(f"/api/avatars/{edited}")).json()["assets"]
        assert new["uvset.json"] != old["uvset.json"]
        took = await wait_until(lambda: everyone_has("uvset.json", new["uvset.json"]), 3.0)
        print(f"uvset saved through b: every member has its new URL after {took:.2f} s")
        # a replaced eyes-closed image, through node c (the driver's node, a follower)
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{nodes[2].port}") as c:
            png = (await c.get(new["closed.png"])).content
            inverted = ImageOps.invert(Image.open(io.BytesIO(png)).convert("RGB"))
            buf = io.BytesIO()
            inverted.save(buf, "PNG")
            files = {"file": ("closed.png", buf.getvalue(), "image/png")}
            r = await c.put(f"/api/avatars/{edited}/images/closed", files=files, headers=auth_h)
            assert r.status_code == 200, r.text
            after = r.json()["assets"]
        assert after["closed.png"] != new["closed.png"]
        took = await wait_until(lambda: everyone_has("closed.png", after["closed.png"]), 3.0)
        print(f"closed image replaced through c: every member has its new URL after {took:.2f} s")
    finally:
        await stop_all(members)


class ManifestWatcher(Member):
    """A v5 member that keeps each avatar's manifest URL from its Rosters and updates."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, version=5, **kw)
        self.manifests: dict[str, str] = {}

    def _control(self, raw: str) -> None:
        super()._control(raw)
        msg = decode_control(raw)
        if isinstance(msg, (Roster, RosterUpdate)):
            assert msg.version == 5, raw[:80]
            for m in msg.members:
                self.manifests[m.avatar_id] = m.manifest


async def test_a_follower_member_gets_manifests_that_serve_from_its_node(
    rooms: tuple[Path, list[Room], dict[str, str]], cluster: tuple[RedisServer, list[NodeProcess]]
) -> None:
    import httpx

    from mien_server import auth

    redis, nodes = cluster
    room = rooms[1][1]  # avatars 42-43 (the other tests of this room use 0-6 and 40-41)
    edited, owner_token = rooms[2]["manifested"].split()
    token = auth.sign(SECRET, "join", room.id, [edited], ttl_s=600.0)
    owner = ManifestWatcher("m0@a", nodes[0].url, room.tokens[42], room.avatars[42])
    follower = ManifestWatcher("m1@b", nodes[1].url, room.tokens[43], room.avatars[43])
    await owner.start()  # the first member: its node owns the room
    await follower.start()
    old = await AssetWatcher("m2@c", nodes[2].url, token, edited).start()  # v4: assets inline
    members: list[Member] = [owner, follower, old]
    b = httpx.AsyncClient(base_url=f"http://127.0.0.1:{nodes[1].port}")
    try:
        since = time.monotonic()
        await wait_until(lambda: in_sync(members, since), 10, why=lambda: report(members, since))
        assert owner_of(redis, room) == "a"
        avatars = [room.avatars[42], room.avatars[43], edited]

        async def served_from_b(avatar: str) -> dict[str, str]:
            url = follower.manifests[avatar]
            r = await b.get(url)
            assert r.status_code == 200, (avatar, url, r.text)
            assert r.headers["content-type"] == "application/json"
            got: dict[str, str] = r.json()
            return got

        for avatar in avatars:
            assets = await served_from_b(avatar)
            # the map a v4 member of the same room gets inline, and what REST says
            assert assets == old.assets[avatar]
            assert assets == (await b.get(f"/api/avatars/{avatar}")).json()["assets"]
            for url in assets.values():
                assert (await b.get(url)).status_code == 200, url
        print(f"a v5 member on b: {len(avatars)} manifests from a's Rosters serve from b")
        # an edit through c: the follower's member gets a new manifest, served from b
        before = follower.manifests[edited]
        auth_h = {"Authorization": f"Bearer {owner_token}"}
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{nodes[2].port}") as c:
            uv = (await c.get(f"/api/avatars/{edited}/uvset")).json()
            uv["uv"][0] = [0.25, 0.75]
            r = await c.put(f"/api/avatars/{edited}/uvset", json=uv, headers=auth_h)
            assert r.status_code == 200, r.text
        took = await wait_until(lambda: follower.manifests[edited] != before, 3.0)
        print(f"uvset saved through c: the member on b has its new manifest after {took:.2f} s")
        now = await served_from_b(edited)
        assert now == (await b.get(f"/api/avatars/{edited}")).json()["assets"]
        await wait_until(lambda: old.assets[edited] == now, 3.0)  # v4: the same, inline
        assert (await b.get(before)).status_code == 200  # the old manifest still serves
    finally:
        await b.aclose()
        await stop_all(members)
