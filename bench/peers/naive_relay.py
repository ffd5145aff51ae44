"""Peer 1: the relay a user would write from the FastAPI websockets docs: a ``ConnectionManager``
whose ``broadcast`` sends one prepared string to every connection (the docs' pattern: the message is
received as text and sent on as it is, so it is serialised once, not once per receiver), one JSON
text message per state update in and out, library defaults (uvicorn's default websocket stack; the
bots offer no permessage-deflate, so frames go uncompressed), TCP_NODELAY on (as uvicorn sets it for
mien; ``listen.py``). One room: everyone connected. Usage: ``python bench/peers/naive_relay.py
[--port 0]``; prints ``PORT n``."""

from __future__ import annotations

import asyncio

import uvicorn
from fastapi import FastAPI, WebSocket, WebSocketDisconnect
from listen import listen_from_args


class ConnectionManager:
    def __init__(self) -> None:
        self.active_connections: list[WebSocket] = []

    async def connect(self, websocket: WebSocket) -> None:
        await websocket.accept()
        self.active_connections.append(websocket)

    def disconnect(self, websocket: WebSocket) -> None:
        self.active_connections.remove(websocket)

    async def broadcast(self, message: str) -> None:
        for connection in self.active_connections:
            await connection.send_text(message)


def make_app() -> FastAPI:
    app = FastAPI()
    manager = ConnectionManager()

    @app.websocket("/ws")
    async def websocket_endpoint(websocket: WebSocket) -> None:
        await manager.connect(websocket)
        try:
            while True:
                data = await websocket.receive_text()
                await manager.broadcast(data)
        except WebSocketDisconnect:
            manager.disconnect(websocket)
        except RuntimeError:  # sending to a connection that just went away
            manager.disconnect(websocket)

    return app


def main() -> None:
    sock = listen_from_args(__doc__)
    config = uvicorn.Config(make_app(), log_level="warning")
    asyncio.run(uvicorn.Server(config).serve(sockets=[sock]))


if __name__ == "__main__":
    main()
