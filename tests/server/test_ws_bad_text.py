"""Hostile text messages over a real socket (issue 14, findings 5 and 8): a control
message nested 10,000 deep closes 4400 with a reason (it used to drop the socket with no
close code and a RecursionError traceback), and a text frame that is not UTF-8 closes
1007; each is logged in one line, with no traceback."""

from __future__ import annotations

import asyncio
import logging
import os
import struct

import pytest
from realtime_helpers import directory, serve, settings, token

from mien_protocol.codec import PROTOCOL_VERSION, encode_control
from mien_protocol.messages import Hello

TEXT, CONT = 0x1, 0x0


def client_frame(opcode: int, payload: bytes, fin: bool = True) -> bytes:
    """A masked frame as a client sends it (RFC 6455 5.2)."""
    mask = os.urandom(4)
    n = len(payload)
    head = bytes([(0x80 if fin else 0) | opcode])
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 1 << 16:
        head += bytes([0x80 | 126]) + struct.pack(">H", n)
    else:
        head += bytes([0x80 | 127]) + struct.pack(">Q", n)
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


async def close_after(url: str, tok: str, frames: list[bytes], hello: bool = True) -> bytes:
    """Upgrade, send the Hello (or not) and ``frames``; -> the close frame's payload
    (code and reason) the server sends."""
    host, port = url.removeprefix("ws://").split(":")
    reader, writer = await asyncio.open_connection(host, int(port))
    writer.write(
        f"GET /ws?token={tok} HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\n"
        "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        "Sec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 5)
    assert head.startswith(b"HTTP/1.1 101"), head
    if hello:
        writer.write(client_frame(TEXT, encode_control(Hello(PROTOCOL_VERSION, tok)).encode()))
    for f in frames:
        writer.write(f)
    await writer.drain()
    data = b""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + 5
    while loop.time() < deadline:
        chunk = await asyncio.wait_for(reader.read(65536), deadline - loop.time())
        if not chunk:
            break
        data += chunk
        # server frames are unmasked; a close frame (0x88) with a 7-bit length ends it
        at = data.rfind(b"\x88")
        if at >= 0 and len(data) >= at + 2 + data[at + 1]:
            writer.close()
            return data[at + 2 : at + 2 + data[at + 1]]
    writer.close()
    raise AssertionError(f"no close frame; got {data[-80:]!r}")


def lines_about(caplog: pytest.LogCaptureFixture, what: str) -> list[logging.LogRecord]:
    return [r for r in caplog.records if what in r.getMessage()]


@pytest.mark.parametrize("hello", [True, False], ids=["after-hello", "as-hello"])
def test_deep_control_message_closes_4400(caplog: pytest.LogCaptureFixture, hello: bool) -> None:
    deep = ("[" * 10_000 + "]" * 10_000).encode()

    async def go() -> bytes:
        async with serve(settings(), directory()) as srv:
            return await close_after(
                srv.url, token(avatars=("a0",)), [client_frame(TEXT, deep)], hello=hello
            )

    with caplog.at_level(logging.INFO):
        close = asyncio.run(go())
    code = struct.unpack(">H", close[:2])[0]
    assert code == 4400, close
    assert b"nested 10000 levels deep" in close[2:]
    logged = lines_about(caplog, "nested 10000 levels deep")
    assert len(logged) == 1 and "4400" in logged[0].getMessage()
    assert not [r for r in caplog.records if r.exc_info or "Traceback" in r.getMessage()]


@pytest.mark.parametrize(
    "frames",
    [
        [client_frame(TEXT, b"\xff\xfe not text")],
        # fragmented: the bad byte only in the continuation
        [client_frame(TEXT, b'{"type": "er', fin=False), client_frame(CONT, b'ror\xc3"}')],
    ],
    ids=["whole", "fragmented"],
)
def test_invalid_utf8_text_closes_1007_in_one_log_line(
    caplog: pytest.LogCaptureFixture, frames: list[bytes]
) -> None:
    async def go() -> bytes:
        async with serve(settings(), directory()) as srv:
            return await close_after(srv.url, token(avatars=("a0",)), frames)

    with caplog.at_level(logging.INFO):
        close = asyncio.run(go())
    assert struct.unpack(">H", close[:2])[0] == 1007, close
    logged = lines_about(caplog, "invalid UTF-8")
    assert len(logged) == 1, [r.getMessage() for r in caplog.records]
    assert "1007" in logged[0].getMessage() and "\n" not in logged[0].getMessage()
    assert not [r for r in caplog.records if r.exc_info or "Traceback" in r.getMessage()]
