"""Helpers for the headless-client tests: the real server (``create_app`` on uvicorn, with
the very options ``mien serve`` uses) on 127.0.0.1 and an ephemeral port, in a thread of
this process, restartable on the same port and data folder; one GL context; small image
checks."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np
import uvicorn
from PIL import Image

from mien_server.commands import uvicorn_config
from mien_server.settings import Settings

T = TypeVar("T")


@dataclass
class ServerThread:
    """uvicorn serving ``create_app(settings)`` in a background thread."""

    data_dir: Path
    port: int = 0
    server: uvicorn.Server | None = None
    thread: threading.Thread | None = None
    sock: socket.socket | None = field(default=None, repr=False)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> ServerThread:
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(("127.0.0.1", self.port))
        sock.listen(128)
        self.port = sock.getsockname()[1]
        settings = Settings(host="127.0.0.1", port=self.port, data_dir=self.data_dir)
        self.sock = sock
        self.server = uvicorn.Server(uvicorn_config(settings, log_level="warning"))
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [sock]}, daemon=True, name="uvicorn"
        )
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        if self.server is not None and self.thread is not None:
            self.server.should_exit = True
            self.thread.join(15)
            assert not self.thread.is_alive(), "uvicorn did not stop"
        if self.sock is not None:
            self.sock.close()
        self.server = self.thread = self.sock = None


async def eventually(
    fn: Callable[[], Awaitable[T]], ok: Callable[[T], bool], timeout: float = 5.0
) -> T:
    """Call ``fn`` until ``ok(result)`` or the timeout; returns the last result."""
    deadline = time.monotonic() + timeout
    while True:
        out = await fn()
        if ok(out) or time.monotonic() > deadline:
            return out
        await asyncio.sleep(0.05)


def region_change(a: Image.Image, b: Image.Image, box: tuple[int, int, int, int]) -> float:
    """Mean absolute RGB difference of two images inside ``box`` (0..255)."""
    x = np.asarray(a.convert("RGB").crop(box), dtype=np.float64)
    y = np.asarray(b.convert("RGB").crop(box), dtype=np.float64)
    return float(np.abs(x - y).mean())
