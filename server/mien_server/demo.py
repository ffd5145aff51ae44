"""``python -m mien_server.demo``: seed a room "demo" with avatars made from the two
sample portraits (scikit-image's astronaut, matplotlib's Grace Hopper; the ``demo``
extra) and three synthetic faces, then serve at http://127.0.0.1:8000 and print the
room's links. Seeding is idempotent: what it made is recorded in ``data_dir/demo.json``
(0600, with the owner tokens and the room key, so bots can drive the avatars), and a rerun
makes only what is missing."""

from __future__ import annotations

import argparse
import asyncio
import importlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import uvicorn

from mien_face.fit import fit_photo
from mien_face.images import encode_png
from mien_face.synthetic import make_face
from mien_server import auth
from mien_server.app import resolve_secret
from mien_server.commands import settings_from_args, uvicorn_config
from mien_server.routers import images
from mien_server.settings import Settings
from mien_server.store import Store

ROOM_ID = "demo"
Face = tuple[bytes, tuple[float, ...], tuple[float, ...], bytes | None]


def _portrait(
    module: str, rel: str, pupils: tuple[float, ...], nose: tuple[float, ...]
) -> Callable[[], Face | None]:
    def load() -> Face | None:
        try:
            mod = importlib.import_module(module)
        except ImportError:
            return None
        path = Path(str(mod.__file__)).parent / rel
        return path.read_bytes(), pupils, nose, None

    return load


def _synthetic(seed: int) -> Callable[[], Face]:
    def load() -> Face:
        im, pupils, nose = make_face(seed)
        closed, _, _ = make_face(seed, closed=True)
        return encode_png(im), pupils, nose, encode_png(closed)

    return load


FACES: dict[str, Callable[[], Face | None]] = {
    "Eileen (astronaut)": _portrait(
        "skimage", "data/astronaut.png", (203, 100.6, 246, 103.6), (224, 126)
    ),
    "Grace Hopper": _portrait(
        "matplotlib",
        "mpl-data/sample_data/grace_hopper.jpg",
        (222.5, 190, 302.5, 187),
        (265, 242.5),
    ),
    "Synthetic 1": _synthetic(1),
    "Synthetic 2": _synthetic(2),
    "Synthetic 3": _synthetic(3),
}


@dataclass(frozen=True, slots=True)
class Demo:
    room: str
    avatars: dict[str, dict[str, str]]  # name -> {id, owner_token}
    room_key: str | None
    invite_url: str
    join_url: str  # a join token naming every demo avatar (drives them all)


def _fit(face: Face, name: str, max_pixels: int) -> images.Fitted:
    photo, pupils, nose, closed = face
    bundle = fit_photo(
        photo, pupils, nose=nose, eyes_closed=closed, name=name, max_pixels=max_pixels
    )
    return images.fitted(bundle)


def _write_private(path: Path, doc: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(doc, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


async def seed(settings: Settings, *, log: Callable[[str], None] = print) -> Demo:
    """Make the demo room and avatars that are missing; returns what exists now."""
    settings = resolve_secret(settings)
    secret = settings.secret or ""  # resolve_secret set it
    state_path = settings.data_dir / "demo.json"
    state: dict[str, Any] = json.loads(state_path.read_text()) if state_path.exists() else {}
    known: dict[str, dict[str, str]] = dict(state.get("avatars", {}))
    store = Store(settings.db_url())
    await store.open()
    try:
        for name, load in FACES.items():
            entry = known.get(name)
            if entry and await store.get_avatar(entry["id"]) is not None:
                continue
            face = load()
            if face is None:
                log(f"demo: skipping {name} (install mien[demo] for the sample portraits)")
                continue
            fitted = await asyncio.to_thread(_fit, face, name, settings.max_pixels)
            rec, token = await store.create_avatar(
                name,
                fitted.files,
                uvset=fitted.uvset,
                meta=fitted.meta,
                texture_size=fitted.texture_size,
                # bound to the avatar's id, as the REST API mints them
                mint_token=lambda avatar_id: auth.owner_token(secret, avatar_id),
            )
            known[name] = {"id": rec.id, "owner_token": token}
            log(f"demo: made avatar {name} ({rec.id})")
        room_key = state.get("room_key")
        if await store.get_room(ROOM_ID) is None:
            _, room_key = await store.create_room(
                "demo", settings.max_members_per_room, room_id=ROOM_ID
            )
            log("demo: made room demo")
    finally:
        await store.close()
    _write_private(state_path, {"room": ROOM_ID, "room_key": room_key, "avatars": known})
    tokens = auth.Tokens.from_settings(settings)
    base = settings.base_url()
    invite = tokens.sign("invite", ROOM_ID, ttl_s=30 * 24 * 3600)
    join = tokens.sign(
        "join",
        ROOM_ID,
        [a["id"] for a in known.values()],
        ttl_s=settings.join_token_ttl_s,
        now=time.time(),
    )
    return Demo(
        room=ROOM_ID,
        avatars=known,
        room_key=room_key,
        invite_url=f"{base}/#room={ROOM_ID}&invite={invite}",
        join_url=f"{base}/#room={ROOM_ID}&token={join}",
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mien_server.demo", description=__doc__)
    ap.add_argument("--host", default=None)
    ap.add_argument("--port", type=int, default=None)
    ap.add_argument("--data", type=Path, default=None, help="data folder (default ./var)")
    ap.add_argument("--seed-only", action="store_true", help="seed, print links, exit")
    args = ap.parse_args(argv)
    settings = resolve_secret(settings_from_args(args))
    demo = asyncio.run(seed(settings))
    print(f"\nmien demo: room '{demo.room}' with {len(demo.avatars)} avatars")
    print(f"  watch / join with your own avatar: {demo.invite_url}")
    print(f"  drive the demo avatars:            {demo.join_url}\n", flush=True)
    if args.seed_only:
        return 0
    uvicorn.Server(uvicorn_config(settings)).run()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
