"""Who the server believes, and what it writes down (issue 14, findings 4 and 9), against
real servers over real sockets: join tokens never reach the log (a real ``mien serve``'s
captured output, grepped after real joins, by URL and by subprotocol), and
``X-Forwarded-For`` / ``Forwarded`` count only from ``MIEN_TRUSTED_PROXIES``."""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.typing import Subprotocol

from mien_protocol.codec import PROTOCOL_VERSION, decode_control, encode_control
from mien_protocol.errors import CloseCode
from mien_protocol.messages import Hello, Roster
from mien_server import redact
from mien_server.forwarded import TrustedProxies, client_from_chain, forwarded_chain
from mien_server.settings import Settings

if TYPE_CHECKING:
    from serve_process import ServeProcess

SECRET = "transport-trust-tests-secret-0123456789abcdef"


def room_and_token(base: str) -> tuple[dict[str, Any], str]:
    room = httpx.post(f"{base}/api/rooms", json={"name": "trust"}, timeout=10).json()
    r = httpx.post(
        f"{base}/api/rooms/{room['id']}/tokens",
        json={},
        headers={"X-Room-Key": room["room_key"]},
        timeout=10,
    )
    assert r.status_code in (200, 201), r.text
    return room, str(r.json()["token"])


async def ws_join(
    ws_base: str, token: str, *, subprotocol: bool = False, headers: dict[str, str] | None = None
) -> ClientConnection:
    """A websocket that has said Hello and got its Roster."""
    if subprotocol:
        ws = await connect(
            f"{ws_base}/ws",
            subprotocols=[Subprotocol("mien"), Subprotocol(f"mien.token.{token}")],
            additional_headers=headers,
            open_timeout=10,
        )
        assert ws.subprotocol == "mien"  # the server selects mien, never the token
    else:
        ws = await connect(
            f"{ws_base}/ws?token={token}", additional_headers=headers, open_timeout=10
        )
    await ws.send(encode_control(Hello(PROTOCOL_VERSION, token)))
    roster = decode_control(await asyncio.wait_for(ws.recv(), 10))  # type: ignore[arg-type]
    assert isinstance(roster, Roster), roster
    return ws


def reply_on_last(port: int, n: int, head: bytes) -> bytes:
    """Open ``n`` connections to 127.0.0.1:``port`` and send ``head`` on the last while
    the others stay open: the start of its reply."""
    socks = [socket.create_connection(("127.0.0.1", port)) for _ in range(n)]
    try:
        socks[-1].sendall(head)
        socks[-1].settimeout(5)
        return socks[-1].recv(200)
    finally:
        for s in socks:
            s.close()


async def close_code(ws: ClientConnection) -> int | None:
    with pytest.raises(ConnectionClosed):
        while True:
            await asyncio.wait_for(ws.recv(), 10)
    return ws.close_code


# -- finding 4: no token in any log line --------------------------------------------------


async def test_tokens_never_reach_the_server_log(
    spawn_server: Callable[..., ServeProcess], tmp_path: Path
) -> None:
    child = spawn_server(tmp_path, secret=SECRET)
    base = child.url
    try:
        room, tok_query = room_and_token(base)
        _, tok_proto = room_and_token(base)
        ws_base = child.ws_url
        a = await ws_join(ws_base, tok_query)  # the token in the URL: uvicorn logs that URL
        b = await ws_join(ws_base, tok_proto, subprotocol=True)
        # a refused token is logged too (its handshake line), and REST with ?token=
        try:
            bad = await connect(f"{ws_base}/ws?token={tok_query}x", open_timeout=10)
        except InvalidStatus:
            pass  # refused at the handshake
        else:
            assert await close_code(bad) == CloseCode.BAD_TOKEN
        httpx.get(f"{base}/healthz?token={tok_query}&invite={room['invite_token']}", timeout=5)
        await a.close()
        await b.close()
        time.sleep(0.3)
    finally:
        child.stop()
    text = child.log.read_text()
    assert "WebSocket /ws?token=[redacted]" in text, text[-3000:]  # the line is there ...
    assert "/healthz?token=[redacted]&invite=" in text
    for secret in (tok_query, tok_proto, room["room_key"], room["invite_token"]):
        assert secret not in text  # ... but no token in it
        assert secret[-24:] not in text  # nor any tail of one


def test_every_log_record_is_redacted(caplog: pytest.LogCaptureFixture) -> None:
    redact.install()
    redact.install()  # idempotent
    assert redact.installed()
    tok = "eyJhbGciOiJIUzI1NiJ9.eyJyb29tIjoiciJ9.c2lnbmF0dXJlX2J5dGVz"
    log = logging.getLogger("mien.test.redact")
    with caplog.at_level(logging.INFO, logger="mien.test.redact"):
        log.info('%s - "WebSocket %s" [accepted]', "127.0.0.1:5", f"/ws?token={tok}&v=1")
        log.info("owner %s", f"Bearer {tok}")
        try:
            raise ValueError(f"bad token {tok}")
        except ValueError:
            log.exception("failed")
    text = caplog.text
    assert tok not in text and tok[-12:] not in text
    assert 'WebSocket /ws?token=[redacted]&v=1" [accepted]' in text
    assert "Bearer [redacted]" in text and "ValueError: bad token [redacted]" in text


@pytest.mark.parametrize(
    ("line", "expect"),
    [
        ("GET /ws?token=abc.def HTTP/1.1", "GET /ws?token=[redacted] HTTP/1.1"),
        ("/x?a=1&owner_token=s3cr3t&b=2", "/x?a=1&owner_token=[redacted]&b=2"),
        (
            "/x?invite_token=q&key=k&api_key=z",
            "/x?invite_token=[redacted]&key=[redacted]&api_key=[redacted]",
        ),
        (
            "Sec-WebSocket-Protocol: mien, mien.token.abc",
            "Sec-WebSocket-Protocol: mien, mien.token.[redacted]",
        ),
        (
            "/r?room_key=k1&X-Api-Key=k2&invite=i&password=p",
            "/r?room_key=[redacted]&X-Api-Key=[redacted]&invite=[redacted]&password=[redacted]",
        ),
        ("/api/rooms?monkey=1&keyboard=2", "/api/rooms?monkey=1&keyboard=2"),  # not keys
        ("GET /healthz HTTP/1.1 200", "GET /healthz HTTP/1.1 200"),
    ],
)
def test_redact_patterns(line: str, expect: str) -> None:
    assert redact.redact(line) == expect


# -- finding 9: forwarded headers only from trusted proxies -----------------------------------


def test_forwarded_parsing() -> None:
    trusted = TrustedProxies.parse("10.0.0.0/8, 192.0.2.7")
    assert "10.1.2.3" in trusted and "192.0.2.7" in trusted and "192.0.2.8" not in trusted
    assert "::ffff:10.0.0.1" in trusted and "nonsense" not in trusted
    # proxies append: the right-most hop that is not a trusted proxy is the client
    chain, proto = forwarded_chain([(b"x-forwarded-for", b"6.6.6.6, 203.0.113.5, 10.0.0.2")])
    assert client_from_chain(chain, trusted) == "203.0.113.5" and proto is None
    fwd = b'for=6.6.6.6, for="[2001:db8::1]:4711";proto=https, for=10.0.0.3'
    chain, proto = forwarded_chain([(b"forwarded", fwd), (b"x-forwarded-for", b"1.1.1.1")])
    assert client_from_chain(chain, trusted) == "2001:db8::1" and proto == "https"
    assert client_from_chain(forwarded_chain([(b"forwarded", b"for=unknown")])[0], trusted) is None
    with pytest.raises(ValueError, match="MIEN_TRUSTED_PROXIES: 'bogus'"):
        TrustedProxies.parse("10.0.0.0/8,bogus")
    with pytest.raises(ValueError, match="bogus"):
        Settings(trusted_proxies="bogus")
    assert not TrustedProxies.parse("")


async def test_spoofed_forwarded_for_does_not_escape_the_per_address_limit(
    server_factory: Callable[..., Any],
) -> None:
    srv = server_factory(max_connections_per_client=2, secret=SECRET)
    ws_base = srv.url.replace("http", "ws", 1)
    _, tok = room_and_token(srv.url)
    held = [await ws_join(ws_base, tok, headers={"X-Forwarded-For": f"10.0.0.{i}"}) for i in (1, 2)]
    try:
        for spoof in ({"X-Forwarded-For": "10.0.0.3"}, {"Forwarded": "for=10.0.0.4"}):
            ws = await connect(
                f"{ws_base}/ws?token={tok}", additional_headers=spoof, open_timeout=10
            )
            assert await close_code(ws) == CloseCode.TRY_AGAIN_LATER  # all three are 127.0.0.1
    finally:
        for ws in held:
            await ws.close()
    # the HTTP cap likewise counts the TCP peer, whatever the head says
    head = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Forwarded-For: 10.9.9.9\r\n\r\n"
    assert reply_on_last(srv.settings.port, 3, head).startswith(b"HTTP/1.1 429 ")


async def test_a_trusted_proxy_is_believed(server_factory: Callable[..., Any]) -> None:
    srv = server_factory(
        max_connections_per_client=2,
        max_http_connections_per_client=2,
        secret=SECRET,
        trusted_proxies="127.0.0.0/8",
    )
    ws_base = srv.url.replace("http", "ws", 1)
    _, tok = room_and_token(srv.url)
    # three clients behind the proxy: each its own address
    held = [
        await ws_join(ws_base, tok, headers={"X-Forwarded-For": f"198.51.100.{i}"}) for i in (1, 2)
    ]
    held.append(await ws_join(ws_base, tok, headers={"Forwarded": 'for="198.51.100.3:5000"'}))
    try:
        # and one client behind it is still held to its own limit (its third is refused)
        held += [
            await ws_join(ws_base, tok, headers={"X-Forwarded-For": "203.0.113.9"}) for _ in "ab"
        ]
        ws = await connect(
            f"{ws_base}/ws?token={tok}",
            additional_headers={"X-Forwarded-For": "6.6.6.6, 203.0.113.9"},  # left: ignored
            open_timeout=10,
        )
        assert await close_code(ws) == CloseCode.TRY_AGAIN_LATER
    finally:
        for ws in held:
            await ws.close()
    # a trusted proxy's own connections are not capped per address (it carries many)
    head = b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    assert reply_on_last(srv.settings.port, 4, head).startswith(b"HTTP/1.1 200 ")
