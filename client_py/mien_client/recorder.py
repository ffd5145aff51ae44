"""``record``: join a room as a viewer (a join token that names no avatar) and write what
it receives to a recording until stopped or ``duration`` ends. The members' assets are
fetched into the local cache as they appear, so the recording renders later without the
server; the recording itself keeps only their content hashes (in the rosters)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from pathlib import Path

from mien_client.access import RoomAccess
from mien_client.client import RoomClient
from mien_client.recording import RecordingWriter
from mien_client.rest import Api
from mien_protocol.codec import PROTOCOL_VERSION

log = logging.getLogger("mien.record")


async def record(
    api: Api,
    access: RoomAccess,
    out: Path,
    *,
    duration: float | None = None,
    stop: asyncio.Event | None = None,
    started: asyncio.Event | None = None,
) -> RecordingWriter:
    """Record the room into ``out``; returns the (closed) writer with its counts."""
    writer = RecordingWriter(
        out, {"server": api.base_url, "room": access.room_id, "protocol": PROTOCOL_VERSION}
    )
    fetched: set[str] = set()
    pending: set[asyncio.Task[None]] = set()

    async def fetch(avatar_id: str, assets: dict[str, str]) -> None:
        try:
            await api.bundle_files(assets)
        except Exception as e:  # a missing asset must not stop the recording
            log.warning("could not cache the assets of %s: %s", avatar_id, e)

    client = RoomClient(api, access, tap=writer.message)
    writer.manifests = client.manifests  # v5: the maps the Rosters' manifests resolve to
    try:
        await client.start()
        if started is not None:
            started.set()
        stopper = asyncio.ensure_future(stop.wait() if stop is not None else asyncio.Event().wait())
        ended = asyncio.ensure_future(client.wait())
        deadline = None if duration is None else asyncio.get_running_loop().time() + duration
        try:
            while not stopper.done() and not ended.done():
                for avatar_id, assets in client.view.assets.items():
                    if avatar_id not in fetched:
                        fetched.add(avatar_id)
                        task = asyncio.create_task(fetch(avatar_id, assets))
                        pending.add(task)
                        task.add_done_callback(pending.discard)
                timeout = 0.2
                if deadline is not None:
                    left = deadline - asyncio.get_running_loop().time()
                    if left <= 0:
                        break
                    timeout = min(timeout, left)
                await asyncio.wait({stopper, ended}, timeout=timeout)
            if ended.done() and ended.exception() is not None:
                raise ended.exception()  # type: ignore[misc]
        finally:
            stopper.cancel()
            ended.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await stopper
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await ended
        if pending:
            await asyncio.wait(pending, timeout=30)
    finally:
        await client.close()
        writer.close()
    return writer
