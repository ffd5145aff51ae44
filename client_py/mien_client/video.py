"""Offline rendering of a recording: ``Player`` walks its messages into a ``RoomView`` as
a live member would have applied them; ``render_frames`` steps the animation exactly to
each message's arrival time (so the pictures do not depend on the frame rate) and draws
the room at the requested times; ``render_recording`` writes them to MP4 (the ffmpeg that
ships inside the imageio-ffmpeg wheel) or GIF (Pillow) with a progress bar."""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TextIO

from PIL import Image

from mien_client.errors import ClientError, RecordingError
from mien_client.grid import grid_shape
from mien_client.recording import Recording
from mien_client.rest import Api, AssetCache, asset_hash
from mien_client.stage import Stage, composite
from mien_client.view import RoomView
from mien_face.bundle import Bundle
from mien_face.errors import FaceError
from mien_face.render.context import create_context
from mien_protocol.messages import RoomFrame, Snapshot


class Player:
    """Applies a recording's entries, in order, to ``view``."""

    def __init__(self, rec: Recording) -> None:
        self.rec = rec
        self.view = RoomView()
        self.i = 0

    def until(self, t: float) -> Iterator[tuple[float, set[int]]]:
        """Apply every entry up to time ``t``; yields (entry time, slots it changed)."""
        entries = self.rec.entries
        while self.i < len(entries) and entries[self.i].t <= t:
            e = entries[self.i]
            self.i += 1
            m = e.message
            if isinstance(m, Snapshot):
                self.view.receive_snapshot(m)
            elif isinstance(m, RoomFrame):
                self.view.receive_frame(m)
            yield e.t, self.view.take_changed()


async def load_bundles(
    rec: Recording, *, server: str | None = None, cache: AssetCache | None = None
) -> dict[str, Bundle]:
    """Every recorded avatar's bundle, from the cache, else from ``server`` (default: the
    one the recording names)."""
    cache = cache or AssetCache()
    urls = rec.asset_urls()
    missing = {
        a: assets
        for a, assets in urls.items()
        if any(cache.get(asset_hash(u)) is None for u in assets.values())
    }
    if missing:
        base = server or str(rec.header.get("server") or "")
        if not base:
            raise RecordingError("the recording's assets are not cached and no --server is known")
        async with Api(base, cache=cache) as api:
            for a, assets in missing.items():
                try:
                    await api.bundle_files(assets)
                except ClientError as e:
                    raise RecordingError(f"cannot fetch the assets of avatar {a}: {e}") from None
    out: dict[str, Bundle] = {}
    for a, assets in urls.items():
        files: dict[str, bytes] = {}
        for name, url in assets.items():
            data = cache.get(asset_hash(url))
            assert data is not None
            files[name] = data
        try:
            out[a] = Bundle.from_files(files)
        except FaceError as e:
            raise RecordingError(f"the assets of avatar {a} do not make an avatar: {e}") from None
    return out


def render_frames(
    rec: Recording, stage: Stage, times: Iterable[float], shape: tuple[int, int] | None = None
) -> Iterator[tuple[float, Image.Image]]:
    """(t, RGBA picture of the room at t) for each of ``times`` (ascending, seconds from
    the recording's start); the stage must hold every avatar's bundle."""
    player = Player(rec)
    last = 0.0
    for t in times:
        for te, changed in player.until(t):
            stage.step(te - last)
            last = te
            stage.follow(player.view, changed)
        stage.step(t - last)
        last = t
        yield t, stage.render(player.view, shape)


def frame_times(rec: Recording, fps: float) -> list[float]:
    n = max(1, int(rec.duration * fps) + 1)
    return [k / fps for k in range(n)]


class Progress:
    """A one-line progress bar on a terminal (or a line per 10% elsewhere)."""

    def __init__(self, total: int, out: TextIO | None = None, label: str = "rendering") -> None:
        self.total = max(total, 1)
        self.out = out or sys.stderr
        self.label = label
        self.t0 = time.monotonic()
        self.shown = -1

    def update(self, done: int) -> None:
        pct = done * 100 // self.total
        tty = self.out.isatty()
        if not tty and pct // 10 == self.shown // 10 and done != self.total:
            return
        if tty and pct == self.shown and done != self.total:
            return
        self.shown = pct
        rate = done / max(time.monotonic() - self.t0, 1e-9)
        bar = "#" * (pct // 4) + "." * (25 - pct // 4)
        line = f"{self.label} [{bar}] {pct:3d}% {done}/{self.total} frames, {rate:.1f} fps"
        self.out.write(("\r" + line) if tty else line + "\n")
        if tty and done == self.total:
            self.out.write("\n")
        self.out.flush()


def render_recording(
    rec: Recording,
    out: Path,
    *,
    fps: float = 15.0,
    cell: int = 128,
    server: str | None = None,
    cache: AssetCache | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Render ``rec`` to ``out`` (.mp4 or .gif); returns the number of frames."""
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ClientError(f"{out}: the output must be .mp4 or .gif")
    bundles = asyncio.run(load_bundles(rec, server=server, cache=cache))
    ctx = create_context()
    stage = Stage(ctx, cell)
    try:
        for a, b in bundles.items():
            stage.add(a, b)
        times = frame_times(rec, fps)
        shape = grid_shape(max(rec.max_members(), 1))
        frames = (composite(im) for _, im in render_frames(rec, stage, times, shape))
        if suffix == ".gif":
            _write_gif(out, frames, fps, len(times), progress)
        else:
            _write_mp4(out, frames, fps, len(times), progress)
        return len(times)
    finally:
        stage.release()
        ctx.release()


def _write_gif(
    out: Path,
    frames: Iterator[Image.Image],
    fps: float,
    total: int,
    progress: Callable[[int, int], None] | None,
) -> None:
    kept: list[Image.Image] = []
    for i, im in enumerate(frames, 1):
        kept.append(im.quantize(colors=255, method=Image.Quantize.MEDIANCUT))
        if progress:
            progress(i, total)
    kept[0].save(out, save_all=True, append_images=kept[1:], duration=round(1000 / fps), loop=0)


def _write_mp4(
    out: Path,
    frames: Iterator[Image.Image],
    fps: float,
    total: int,
    progress: Callable[[int, int], None] | None,
) -> None:
    try:
        import imageio_ffmpeg  # type: ignore[import-untyped]
    except ImportError:
        raise ClientError("MP4 needs the imageio-ffmpeg package (or write a .gif)") from None
    first = next(frames)
    w, h = first.size
    writer = imageio_ffmpeg.write_frames(
        str(out), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=2
    )
    writer.send(None)
    try:
        writer.send(first.tobytes())
        if progress:
            progress(1, total)
        for i, im in enumerate(frames, 2):
            writer.send(im.tobytes())
            if progress:
                progress(i, total)
    finally:
        writer.close()
