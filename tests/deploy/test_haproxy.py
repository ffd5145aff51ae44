"""Three ``mien serve`` nodes behind haproxy, configured by docker/haproxy.cfg (the file
the compose ``cluster`` profile runs), all on free ports: websocket joins through haproxy
are spread over the nodes (leastconn); SIGTERM on one node makes its /readyz 503, joins
fired at that moment never land on it (haproxy retries a 503 elsewhere), haproxy's check
takes it out (L7 status 503) while it is still running; its members get
1012, rejoin through haproxy on the other nodes, and resync there (Roster and Snapshot,
seen by the members already there, and their state changes flow); the node exits 0 in
its grace. The nodes share the room through a redis-server of the test's own
(MIEN_REDIS_URL), so every member sees all six, before and after the move, and a moved
member's state reaches the members on both other nodes."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import pytest
from deploy_helpers import Haproxy, seed, start_haproxy, start_node, ws_connections
from redis_process import RedisServer
from serve_process import ServeProcess, free_port
from websockets.asyncio.client import ClientConnection, connect
from websockets.typing import Subprotocol

from mien_client.client import RoomClient
from mien_client.rest import Api
from mien_protocol.codec import PROTOCOL_VERSION, decode_control, encode_control
from mien_protocol.errors import CloseCode
from mien_protocol.messages import Fields, Hello, Roster

pytestmark = pytest.mark.slow

DRAIN_S = 5.0
DELAY_S = 3.0  # readyz 503 this long before the sockets close: the check sees it first
MEMBERS = 6
VIEWERS = 8


def wait_down(lb: Haproxy, node: ServeProcess, since: float) -> tuple[float, dict[str, str], bool]:
    """Poll haproxy until ``node``'s server is DOWN -> (seconds since ``since``, its stats
    row, whether the node's process was still running just before that poll)."""
    while time.monotonic() - since < DRAIN_S:
        running = node.proc.poll() is None
        row = lb.servers()[node.name]
        if row["status"].startswith("DOWN"):
            return time.monotonic() - since, row, running
        time.sleep(0.02)
    raise AssertionError(f"{node.name} never marked DOWN: {lb.servers()[node.name]}")


async def view(ws_url: str, token: str) -> ClientConnection:
    """A viewer joined (its Roster read) through the balancer."""
    ws = await connect(
        f"{ws_url}/ws", subprotocols=[Subprotocol("mien"), Subprotocol(f"mien.token.{token}")]
    )
    await ws.send(encode_control(Hello(PROTOCOL_VERSION, token, ())))
    assert isinstance(decode_control(str(await ws.recv())), Roster)
    return ws


async def test_haproxy_spreads_joins_takes_a_draining_node_out_and_its_members_rejoin(
    tmp_path: Path, fitted: Any
) -> None:
    data = tmp_path / "data"
    seeded = await seed(data, fitted, MEMBERS)
    redis = RedisServer(free_port(), tmp_path).start()
    env = {"drain_s": str(DRAIN_S), "drain_delay_s": str(DELAY_S), "redis_url": redis.url}
    nodes = [start_node(f"mien{i}", data, tmp_path, node_name=f"mien{i}", **env) for i in (1, 2, 3)]
    lb = None
    members: list[RoomClient] = []
    try:
        await asyncio.gather(*(asyncio.to_thread(n.wait_ready) for n in nodes))
        lb = start_haproxy(nodes, tmp_path)
        await asyncio.to_thread(lb.wait_status, {"mien1": "UP", "mien2": "UP", "mien3": "UP"})
        async with Api(lb.url) as api:
            for creds in seeded.avatars:
                m = RoomClient(api, seeded.access, [creds], backoff=(0.05, 0.5), give_up_after=15)
                await m.start()
                members.append(m)
            spread = [ws_connections(n) for n in nodes]
            assert spread == [2, 2, 2], f"leastconn spread the joins as {spread}"
            everyone = {c.avatar_id for c in seeded.avatars}
            for m in members:  # one room across the nodes
                await m.wait_for(lambda v: set(v.members.values()) == everyone, timeout=5)

            viewer_tokens = [
                await api.join_token(seeded.access.room_id, key=seeded.access.key)
                for _ in range(VIEWERS)
            ]
            sent = nodes[0].sigterm()
            # from now on, haproxy's view of node 1 is watched (in a thread): when the
            # check marks it DOWN, why, and whether the node was still running then
            watch = asyncio.create_task(asyncio.to_thread(wait_down, lb, nodes[0], sent))
            while (await asyncio.to_thread(nodes[0].readyz))[0] != 503:
                assert time.monotonic() - sent < 5, nodes[0].text()
                await asyncio.sleep(0.01)
            # joins fired now, while haproxy may still count node 1 as UP: one that reaches
            # it gets 503 and is retried on another node (retry-on 503 + redispatch)
            up_at_fire = lb.servers()["mien1"]["status"]
            viewers = await asyncio.gather(*(view(api.ws_url, t) for t in viewer_tokens))
            assert ws_connections(nodes[0]) == 2, "a join landed on the draining node"
            redispatched = int(lb.servers()["mien1"]["wredis"])
            for ws in viewers:
                await ws.close()
            took, row, running = await watch
            assert running, "taken out by the check, not by the exit"
            assert (row["check_status"], row["check_code"]) == ("L7STS", "503"), row
            assert took < DELAY_S, f"haproxy took {took:.2f} s to take the node out"

            movers = []
            for m in members:
                if m.closes:
                    movers.append(m)
            deadline = time.monotonic() + DRAIN_S
            while len(movers) < 2 and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
                movers = [m for m in members if m.closes]
            assert len(movers) == 2, [m.closes for m in members]
            for m in movers:
                assert m.closes[0][0] == CloseCode.SERVICE_RESTART, m.closes
                await m.wait_for(lambda v, m=m: m.connects == 2 and v.synced, timeout=5)
            rejoined = time.monotonic() - sent
            assert rejoined < DELAY_S + 2.0, f"members back {rejoined:.2f} s after SIGTERM"
            while nodes[0].proc.poll() is None:
                assert time.monotonic() - sent < DRAIN_S + 2, nodes[0].text()
                await asyncio.sleep(0.05)
            assert nodes[0].proc.returncode == 0, nodes[0].text()
            exited = time.monotonic() - sent
            assert exited < DRAIN_S
            assert [ws_connections(n) for n in nodes[1:]] in ([3, 3], [4, 2], [2, 4])
            print(
                f"\nSIGTERM -> haproxy DOWN {took:.2f} s, members rejoined {rejoined:.2f} s, "
                f"exit {exited:.2f} s (drain delay {DELAY_S} s); {VIEWERS} joins fired with "
                f"node 1 {up_at_fire}: {redispatched} reached it and were redispatched"
            )

            # resynced where they landed: every member sees all six again, and each moved
            # member's state reaches all the others, on both remaining nodes
            for m in members:
                await m.wait_for(
                    lambda v: set(v.members.values()) == everyone and v.synced, timeout=5
                )
            for i, m in enumerate(movers):
                me = m.avatars[0].avatar_id
                m.set_state(me, Fields(expressions=((2 + i, 1.0),)))
                for p in members:
                    if p is m:
                        continue
                    await p.wait_for(
                        lambda v, me=me, i=i: any(
                            a == me and v.targets[s].expressions == ((2 + i, 1.0),)
                            for s, a in v.members.items()
                        ),
                        timeout=5,
                    )
    finally:
        for m in members:
            await m.close()
        if lb is not None:
            lb.stop()
        for n in nodes:
            n.stop()
        redis.stop()
