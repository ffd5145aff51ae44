"""The load-test bots speak protocol v5 (issue 15): their Hello asks for it, so the
Rosters of a big room's join storm name each member's manifest (~130 B an entry) instead
of its assets (~1 kB); a bot needs only its driven slots from the Roster, which it reads
from a v5 one as from a v4 one. Checked against a peer on 127.0.0.1 that records the
Hello and answers as a server does."""

from __future__ import annotations

import json
import socket
import threading

from mien_loadtest.bots import _connect
from mien_protocol.codec import encode
from mien_protocol.messages import Snapshot


def _server_frame(payload: bytes, text: bool) -> bytes:
    op, n = 0x81 if text else 0x82, len(payload)
    head = bytes((op, n)) if n < 126 else bytes((op, 126)) + n.to_bytes(2, "big")
    return head + payload


def _recv(conn: socket.socket, n: int) -> bytes:
    out = b""
    while len(out) < n:
        chunk = conn.recv(n - len(out))
        assert chunk, "the bot closed early"
        out += chunk
    return out


def _peer(listener: socket.socket, hellos: list[object], roster: dict[str, object]) -> None:
    conn, _ = listener.accept()
    with conn:
        buf = b""
        while b"\r\n\r\n" not in buf:
            buf += conn.recv(4096)
        conn.sendall(
            b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\r\n"
        )
        op, n = _recv(conn, 2)
        assert op == 0x81 and n & 0x80 and (n & 0x7F) < 126  # a masked text frame
        mask = _recv(conn, 4)
        payload = bytes(b ^ mask[i % 4] for i, b in enumerate(_recv(conn, n & 0x7F)))
        hellos.append(json.loads(payload))
        conn.sendall(_server_frame(json.dumps(roster, separators=(",", ":")).encode(), True))
        conn.sendall(_server_frame(encode(Snapshot(1, 0)), False))
        conn.recv(1)  # until the bot closes


def test_a_bot_asks_for_v5_and_takes_a_v5_roster() -> None:
    roster = {
        "type": "roster",
        "version": 5,
        "room": "r",
        "members": [{"slot": 3, "avatar_id": "bot-3", "manifest": "/assets/" + "a" * 64}],
        "driven": [3],
        "expression_library": "",
    }
    hellos: list[object] = []
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        port = listener.getsockname()[1]
        peer = threading.Thread(target=_peer, args=(listener, hellos, roster), daemon=True)
        peer.start()
        cfg = {"host": "127.0.0.1", "port": port, "path": "/ws", "target": "mien"}
        sock, slots, _ = _connect(cfg, {"token": "tok"})
        sock.close()
        peer.join(5)
    assert hellos == [{"type": "hello", "version": 5, "token": "tok", "claims": []}]
    assert slots == [3]
