"""Peer 2: a plain ``websockets`` server that relays every binary message (the bots send 13 bytes:
slot, mask and the whole state) to every connection with ``websockets.broadcast()``,
permessage-deflate off, TCP_NODELAY on (``listen.py``). One room: everyone connected. Usage:
``python bench/peers/ws_broadcast.py [--port 0]``; prints ``PORT n``."""

from __future__ import annotations

import asyncio
import socket

import websockets
from listen import listen_from_args
from websockets.asyncio.server import ServerConnection, serve

CLIENTS: set[ServerConnection] = set()


async def handler(ws: ServerConnection) -> None:
    CLIENTS.add(ws)
    try:
        async for message in ws:
            websockets.broadcast(CLIENTS, message)
    except websockets.ConnectionClosed:
        pass
    finally:
        CLIENTS.discard(ws)


async def run(sock: socket.socket) -> None:
    async with serve(handler, sock=sock, compression=None, max_queue=None) as server:
        await server.serve_forever()


def main() -> None:
    sock = listen_from_args(__doc__)
    asyncio.run(run(sock))


if __name__ == "__main__":
    main()
