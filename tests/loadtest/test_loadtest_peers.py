"""The sweep's peers are fair: each accepted connection has TCP_NODELAY (asyncio sets it
only on sockets made with IPPROTO_TCP; a bare socket.socket() ran the peers with Nagle
on), and the batching peer, driven by the real bots, delivers every update in batches of
13-byte states at most 90 times a second, which the report counts per receiver."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from mien_loadtest.runner import Options, run

PEERS = Path(__file__).resolve().parents[2] / "bench" / "peers"
sys.path.insert(0, str(PEERS))
from listen import listen_socket  # noqa: E402


async def _accepted_nodelay(sock: socket.socket) -> int:
    got: asyncio.Future[int] = asyncio.get_running_loop().create_future()

    async def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        s = writer.get_extra_info("socket")
        got.set_result(s.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
        writer.close()

    server = await asyncio.start_server(on_client, sock=sock)
    port = sock.getsockname()[1]
    try:
        _, w = await asyncio.open_connection("127.0.0.1", port)
        value = await asyncio.wait_for(got, 5)
        w.close()
        return value
    finally:
        server.close()
        await server.wait_closed()


def test_the_peers_listening_socket_gives_connections_tcp_nodelay() -> None:
    assert asyncio.run(_accepted_nodelay(listen_socket(0))) != 0
    bare = socket.socket()  # what the peers used before: asyncio leaves Nagle on
    bare.bind(("127.0.0.1", 0))
    assert asyncio.run(_accepted_nodelay(bare)) == 0


@contextlib.contextmanager
def peer(name: str) -> Iterator[int]:
    proc = subprocess.Popen([sys.executable, str(PEERS / name)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("PORT "), line
        yield int(line.split()[1])
    finally:
        proc.terminate()
        proc.wait(10)


@pytest.mark.parametrize("script", ["continuous"])
def test_the_batching_peer_delivers_every_update_in_few_messages(script: str) -> None:
    n = 6
    with peer("batching.py") as port:
        doc = run(
            Options(
                avatars=n,
                script=script,
                duration=3.0,
                target="batching",
                server=f"ws://127.0.0.1:{port}/ws",
                progress=False,
            )
        )
    assert doc["errors"] == {} and doc["receivers"] == n
    demand = 30 * n * n
    assert 0.8 * demand <= doc["delivered_updates_per_s"] <= 1.05 * demand
    # 13 bytes a state, and the messages' 2-byte headers shared by the states in them
    assert 13.0 < doc["ws_bytes_per_delivered_update"] < 15.0
    f = doc["receivers_frames"]
    assert f["receivers"] == n
    # at most 90 messages a second to each receiver (a little over for timing at the edges)
    assert 20 <= f["frames_per_s"]["min"] <= f["frames_per_s"]["max"] <= 95
    assert doc["received_messages_per_s"] < doc["delivered_updates_per_s"] / 2
    assert doc["latency_ms"]["samples"] > 50
    # the peer's CPU: its pid found by its listening port (runner.server_pid)
    assert doc["server_cpu_cores"] is not None, (doc["server_pid"], doc.get("nodes"))
    assert doc["server_cpu_cores"] > 0 and doc["bots_cpu_cores"] > 0
