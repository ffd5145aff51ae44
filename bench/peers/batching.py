"""Peer 3, the strongest: a plain ``websockets`` server that batches. It keeps each slot's
latest 13-byte state (the bots send slot, mask and the whole state) and broadcasts the
states that changed since the last broadcast, concatenated in slot order, as one binary
message to every connection with ``websockets.broadcast()`` — at most 90 messages a
second, the first change waiting at most one interval (mien's own ``max_frame_hz``), latest
state wins. permessage-deflate off, TCP_NODELAY on (``listen.py``). One room: everyone
connected. Usage: ``python bench/peers/batching.py [--port 0]``; prints ``PORT n``."""

from __future__ import annotations

import asyncio
import socket

import websockets
from listen import listen_from_args
from websockets.asyncio.server import ServerConnection, serve

MAX_HZ = 90.0
CLIENTS: set[ServerConnection] = set()
STATES: dict[int, bytes] = {}  # slot -> its latest 13 bytes, changed since the last send
CHANGED = asyncio.Event()


async def handler(ws: ServerConnection) -> None:
    CLIENTS.add(ws)
    try:
        async for message in ws:
            if isinstance(message, bytes) and len(message) == 13:
                STATES[int.from_bytes(message[:2], "little")] = message
                CHANGED.set()
    except websockets.ConnectionClosed:
        pass
    finally:
        CLIENTS.discard(ws)


async def broadcaster() -> None:
    loop = asyncio.get_running_loop()
    last = 0.0
    while True:
        await CHANGED.wait()
        wait = last + 1.0 / MAX_HZ - loop.time()
        if wait > 0:
            await asyncio.sleep(wait)
        CHANGED.clear()
        batch = b"".join(STATES[s] for s in sorted(STATES))
        STATES.clear()
        last = loop.time()
        websockets.broadcast(CLIENTS, batch)


async def run(sock: socket.socket) -> None:
    async with serve(handler, sock=sock, compression=None, max_queue=None) as server:
        task = asyncio.create_task(broadcaster())
        try:
            await server.serve_forever()
        finally:
            task.cancel()


def main() -> None:
    sock = listen_from_args(__doc__)
    asyncio.run(run(sock))


if __name__ == "__main__":
    main()
