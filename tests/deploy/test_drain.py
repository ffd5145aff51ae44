"""SIGTERM drains a real ``mien serve``: /readyz answers 503 (draining) at once while
/healthz stays 200, a new websocket handshake is refused with HTTP 503, every live member
gets close 1012 with a reason (mien_client records it), and the process exits 0 within
MIEN_DRAIN_S, even when a member never reads the close frame."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from deploy_helpers import seed, start_node
from serve_process import ServeProcess
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus

from mien_client.client import RoomClient
from mien_client.rest import Api
from mien_protocol.codec import PROTOCOL_VERSION, encode_control
from mien_protocol.errors import CloseCode
from mien_protocol.messages import Claim, Hello

pytestmark = pytest.mark.slow

DRAIN_S = 4.0
DELAY_S = 1.0


async def wait_exit(node: ServeProcess, since: float, limit: float) -> float:
    while node.proc.poll() is None:
        assert time.monotonic() - since < limit + 3, f"still running: {node.text()}"
        await asyncio.sleep(0.05)
    return time.monotonic() - since


async def test_sigterm_drains_readyz_503_joins_refused_members_1012_exit_0(
    tmp_path: Path, fitted: Any
) -> None:
    seeded = await seed(tmp_path / "data", fitted, 4)
    node = start_node(
        "node", tmp_path / "data", tmp_path, drain_s=str(DRAIN_S), drain_delay_s=str(DELAY_S)
    )
    try:
        await asyncio.to_thread(node.wait_ready)
        assert node.readyz() == (200, {"ready": True, "state": "serving", "reason": "serving"})
        async with Api(node.url) as api:
            members = [
                RoomClient(api, seeded.access, [c], reconnect=False) for c in seeded.avatars[:2]
            ]
            for m in members:
                await m.start()
            await members[1].wait_for(lambda v: len(v.members) == 2)
            # a third member that stops reading: it never sees (or answers) the close
            deaf = seeded.avatars[2]
            token = await api.join_token(
                seeded.access.room_id, key=seeded.access.key, avatars=[deaf]
            )
            ws = await connect(f"{api.ws_url}/ws?token={token}")
            claims = (Claim(deaf.avatar_id, deaf.owner_token),)
            await ws.send(encode_control(Hello(PROTOCOL_VERSION, token, claims)))
            await ws.recv()  # the roster: joined
            await members[1].wait_for(lambda v: len(v.members) == 3)
            ws.transport.pause_reading()
            late_token = await api.join_token(
                seeded.access.room_id, key=seeded.access.key, avatars=[seeded.avatars[3]]
            )

            sent = node.sigterm()
            deadline = sent + 0.8
            while True:  # readiness goes false at once; liveness stays true
                status, body = await asyncio.to_thread(node.readyz)
                if status == 503:
                    break
                assert time.monotonic() < deadline, body
                await asyncio.sleep(0.02)
            assert body["ready"] is False and body["state"] == "draining"
            assert "draining" in body["reason"]
            assert httpx.get(node.url + "/healthz", timeout=2).status_code == 200
            # a join during the drain is refused before the upgrade: 503 (a load balancer
            # retries it on another node), and the members still here are not closed yet
            with pytest.raises(InvalidStatus) as refused:
                await connect(f"{api.ws_url}/ws?token={late_token}")
            assert refused.value.response.status_code == 503
            assert all(m.joined for m in members)

            for m in members:  # then every live member: 1012 with the reason
                await m.wait_for(lambda v, m=m: bool(m.closes), timeout=DRAIN_S)
                code, reason = m.closes[0]
                assert code == CloseCode.SERVICE_RESTART
                assert "draining" in reason and "reconnect" in reason
            closed_after = time.monotonic() - sent
            assert DELAY_S - 0.1 <= closed_after < DELAY_S + 1.5
            for m in members:
                await m.close()
        took = await wait_exit(node, sent, DRAIN_S)
        ws.transport.abort()
        print(f"\nSIGTERM -> 1012 at {closed_after:.2f} s (delay {DELAY_S} s), exit {took:.2f} s")
        assert node.proc.returncode == 0, node.text()
        # well inside the grace: nothing waits on the deaf member's side of the close
        assert took < DELAY_S + 2.0, f"exited {took:.2f} s after SIGTERM; grace {DRAIN_S}"
        assert "drained: 3 websockets closed with 1012" in node.text()
    finally:
        node.stop()
