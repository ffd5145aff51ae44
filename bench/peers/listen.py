"""The peers' listening socket: bound here so that the peer can print its port before
its server starts, and made as asyncio needs to set TCP_NODELAY on every accepted
connection (it does so only for sockets whose protocol is IPPROTO_TCP; a bare
``socket.socket()`` has protocol 0, so a peer would run with Nagle on while uvicorn
sets TCP_NODELAY for mien). The option is also set on the listener, which Linux copies
to the connections it accepts. ``listen_from_args`` is every peer's command line:
``--port N`` (0, the default: a free one), the port printed as ``PORT n`` once bound."""

from __future__ import annotations

import argparse
import socket


def listen_socket(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.bind(("127.0.0.1", port))
    return sock


def listen_from_args(description: str | None) -> socket.socket:
    """The socket named by ``--port`` on the command line, its port printed as ``PORT n``
    (what bench/sweep.py and the tests read) before the peer's server starts."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--port", type=int, default=0)
    sock = listen_socket(ap.parse_args().port)
    print("PORT", sock.getsockname()[1], flush=True)
    return sock
