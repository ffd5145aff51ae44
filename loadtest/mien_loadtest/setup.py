"""Rooms, avatars and join tokens for a load test. With ``--spawn`` the store of the
server about to be started is seeded directly (one fitted synthetic face, stored under as
many avatar ids as needed: a REST upload costs ~150 ms an avatar, this ~5 ms) and join
tokens are signed with the secret the server is given; with ``--server`` everything goes
through the REST API (room key, bundle uploads, join tokens), each room on its node."""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mien_client.bot import synthetic_photo
from mien_client.rest import Api, Credentials


@dataclass(frozen=True)
class Room:
    id: str
    avatars: tuple[str, ...]
    tokens: tuple[str, ...]  # per client: a join token covering that client's avatars


def split(avatars: int, clients: int) -> list[list[int]]:
    """Avatar indices per client: avatar i goes to client i mod clients."""
    out: list[list[int]] = [[] for _ in range(clients)]
    for i in range(avatars):
        out[i % clients].append(i)
    return out


async def seed_store(
    data_dir: Path, secret: str, rooms: int, avatars: int, clients: int, max_members: int
) -> list[Room]:
    """Seed the SQLite store in ``data_dir`` (the server is not running yet)."""
    from mien_face.fit import fit_photo
    from mien_server import auth
    from mien_server.routers import images
    from mien_server.settings import Settings
    from mien_server.store import Store

    settings = Settings(data_dir=data_dir, secret=secret)
    png, pupils, closed = synthetic_photo(0)
    bundle = await asyncio.to_thread(fit_photo, png, pupils, eyes_closed=closed, name="load")
    fitted = await asyncio.to_thread(images.fitted, bundle)
    store = Store(settings.db_url())
    await store.open()
    out: list[Room] = []
    try:
        for r in range(rooms):
            room, _ = await store.create_room(f"load{r}", max_members)
            ids: list[str] = []
            for i in range(avatars):
                rec, _ = await store.create_avatar(
                    f"r{r}a{i}",
                    fitted.files,
                    uvset=fitted.uvset,
                    meta=fitted.meta,
                    texture_size=fitted.texture_size,
                )
                ids.append(rec.id)
            tokens = tuple(
                auth.sign(secret, "join", room.id, [ids[i] for i in part], ttl_s=3600.0)
                for part in split(avatars, clients)
            )
            out.append(Room(room.id, tuple(ids), tokens))
    finally:
        await store.close()
    return out


async def via_rest(
    base_url: str | Sequence[str], rooms: int, avatars: int, clients: int
) -> list[Room]:
    """Make rooms, avatars (bundle uploads of one synthetic face, fitted once) and join
    tokens over REST on a running server; given several servers, room r is made on
    server r mod their number."""
    from mien_face.fit import fit_photo

    bases = [base_url] if isinstance(base_url, str) else list(base_url)
    png, pupils, closed = synthetic_photo(0)
    bundle = fit_photo(png, pupils, eyes_closed=closed, name="load")
    files = bundle.files()
    out: list[Room] = []
    for r in range(rooms):
        async with Api(bases[r % len(bases)]) as api:
            out.append(await _rest_room(api, files, r, avatars, clients))
    return out


async def _rest_room(api: Api, files: dict[str, bytes], r: int, avatars: int, clients: int) -> Room:
    gate = asyncio.Semaphore(8)

    async def one(name: str) -> Credentials:
        async with gate:
            return await api.create_avatar_from_files(files, name=name)

    room = await api.create_room(f"load{r}", max_members=None)
    creds = await asyncio.gather(*(one(f"r{r}a{i}") for i in range(avatars)))
    tokens = []
    for part in split(avatars, clients):
        tokens.append(
            await api.join_token(room["id"], key=room["room_key"], avatars=[creds[i] for i in part])
        )
    return Room(room["id"], tuple(c.avatar_id for c in creds), tuple(tokens))
