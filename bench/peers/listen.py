"""The peers' listening socket: bound here so that the peer can print its port before
its server starts, and made as asyncio needs to set TCP_NODELAY on every accepted
connection (it does so only for sockets whose protocol is IPPROTO_TCP; a bare
``socket.socket()`` has protocol 0, so a peer would run with Nagle on while uvicorn
sets TCP_NODELAY for mien). The option is also set on the listener, which Linux copies
to the connections it accepts."""

from __future__ import annotations

import socket


def listen_socket(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.bind(("127.0.0.1", port))
    return sock
