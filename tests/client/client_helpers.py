"""Helpers for the headless-client tests: the real server (``create_app`` on uvicorn, with
the very options ``mien serve`` uses) on 127.0.0.1 and an ephemeral port, in a thread of
this process, restartable on the same port and data folder; one GL context; small image
checks."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TypeVar

import numpy as np
from PIL import Image

from mien_server.embedded import EmbeddedServer
from mien_server.settings import Settings

T = TypeVar("T")


class ServerThread(EmbeddedServer):
    """The real server for the client tests, on 127.0.0.1 and a free port."""

    def __init__(self, data_dir: Path) -> None:
        super().__init__(Settings(host="127.0.0.1", port=0, data_dir=data_dir))
        self.data_dir = data_dir

    @property
    def port(self) -> int:
        return self.settings.port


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
