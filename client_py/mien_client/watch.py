"""``LiveStage``: a viewer connection that animates the room as messages arrive and draws
it on demand (``mien watch``; the tests' live reference). The animation is stepped to
each message's arrival time before the message's targets are taken, the same rule the
offline renderer follows, so live pictures and pictures of a recording agree."""

from __future__ import annotations

import asyncio
import contextlib
import time
from types import TracebackType

import moderngl
from PIL import Image

from mien_client.access import RoomAccess
from mien_client.client import RoomClient
from mien_client.rest import Api
from mien_client.stage import Stage


class LiveStage:
    """``async with LiveStage(api, access, ctx) as live: img = await live.picture()``"""

    def __init__(self, api: Api, access: RoomAccess, ctx: moderngl.Context, cell: int = 128):
        self.api = api
        self.stage = Stage(ctx, cell)
        self.client = RoomClient(api, access, listener=self._on_message)
        self.last = time.monotonic()
        self._loading: set[str] = set()
        self._tasks: set[asyncio.Task[None]] = set()

    async def __aenter__(self) -> LiveStage:
        await self.start()
        return self

    async def __aexit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def start(self) -> None:
        self.last = time.monotonic()
        await self.client.start()
        self.stage.settle()  # what a member sees on joining: everyone at their targets
        self._load()

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in list(self._tasks):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        await self.client.close()
        self.stage.release()

    def _on_message(self, t: float) -> None:
        self.stage.step(t - self.last)
        self.last = t
        self.stage.follow(self.client.view, self.client.view.take_changed())
        self._load()

    def _load(self) -> None:
        for a in self.stage.missing(self.client.view):
            assets = self.client.view.assets.get(a)
            if a in self._loading or not assets:
                continue
            self._loading.add(a)
            task = asyncio.create_task(self._fetch(a, assets))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _fetch(self, avatar_id: str, assets: dict[str, str]) -> None:
        try:
            self.stage.add(avatar_id, await self.api.bundle(assets))
        finally:
            self._loading.discard(avatar_id)

    async def wait_loaded(self, count: int = 1, timeout: float = 10.0) -> None:
        """Until at least ``count`` members are present with their bundles loaded."""
        async with asyncio.timeout(timeout):
            while len(self.stage.visible(self.client.view)) < count or self._loading:
                self._load()
                await asyncio.sleep(0.02)

    def picture(self) -> Image.Image:
        """The room now (RGBA)."""
        now = time.monotonic()
        self.stage.step(now - self.last)
        self.last = now
        return self.stage.render(self.client.view)
