"""``replay``: play a recording into a room in real time. Each recorded avatar gets a copy
on the target server (the same bundle files, uploaded as a new avatar, since only an
avatar's owner may drive it) and its own connection, opened when the avatar joined in the
recording and closed when it left; every state change is sent at its recorded time. The
avatars present at the start join in slot order, so an empty room seats them in the same
slots and grid cells as the original."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass

from mien_client.access import RoomAccess
from mien_client.client import RoomClient
from mien_client.errors import ClientError, RecordingError
from mien_client.recording import Recording
from mien_client.rest import Api, Credentials
from mien_client.video import Player
from mien_protocol.messages import DEFAULT_FIELDS, Fields

DEFAULT_EMPTY = Fields()


@dataclass(frozen=True, slots=True)
class Action:
    """At ``t``: ``avatar`` joins (with its state), leaves, or changes ``fields``."""

    t: float
    kind: str  # "join" | "leave" | "update"
    avatar: str
    fields: Fields = DEFAULT_EMPTY


def diff(old: Fields, new: Fields) -> Fields:
    """The fields of full state ``new`` that differ from full state ``old``."""
    return Fields(
        expressions=None if new.expressions == old.expressions else new.expressions,
        eyes=None if new.eyes == old.eyes else new.eyes,
        gaze=None if new.gaze == old.gaze else new.gaze,
        gaze_speed=None if new.gaze_speed == old.gaze_speed else new.gaze_speed,
        head=None if new.head == old.head else new.head,
        wrinkle=None if new.wrinkle == old.wrinkle else new.wrinkle,
    )


def actions(rec: Recording) -> list[Action]:
    """What each avatar did, in time order, from the room as the recorder saw it."""
    player = Player(rec)
    present: dict[str, Fields] = {}
    out: list[Action] = []
    for t, _ in player.until(float("inf")):
        view = player.view
        now = {a: view.targets[s] for s, a in view.members.items() if s in view.targets}
        for a in present.keys() - now.keys():
            out.append(Action(t, "leave", a))
        for _, a in sorted(view.members.items()):
            if a not in now:
                continue
            if a not in present:
                out.append(Action(t, "join", a, diff(DEFAULT_FIELDS, now[a])))
            else:
                d = diff(present[a], now[a])
                if not d.is_empty():
                    out.append(Action(t, "update", a, d))
        present = now
    return out


async def copy_avatars(rec: Recording, api: Api) -> dict[str, Credentials]:
    """A new avatar on ``api``'s server for each recorded one, made of the same files
    (from the local cache, else from the target server, else the recording's server)."""
    urls = rec.asset_urls()
    source = str(rec.header.get("server") or "")
    out: dict[str, Credentials] = {}
    for avatar in rec.avatar_ids():
        assets = urls.get(avatar)
        if not assets:
            raise RecordingError(f"the recording has no roster entry for avatar {avatar}")
        try:
            files = await api.bundle_files(assets)
        except ClientError:
            if not source or source == api.base_url:
                raise
            async with Api(source, cache=api.cache) as src:
                files = await src.bundle_files(assets)
        out[avatar] = await api.create_avatar_from_files(files, name=f"replay-{avatar}"[:64])
    return out


async def replay(
    rec: Recording,
    api: Api,
    access: RoomAccess,
    *,
    speed: float = 1.0,
    on_start: Callable[[float], None] | None = None,
) -> int:
    """Play ``rec`` into the room; returns the number of actions played. ``on_start`` is
    called with the wall-clock time (time.time()) that recording time 0 maps to."""
    plan = actions(rec)
    if not plan:
        raise RecordingError("the recording holds no avatar to replay")
    copies = await copy_avatars(rec, api)
    clients: dict[str, RoomClient] = {}
    t_first = plan[0].t
    try:
        # Whoever is there at the start joins first, in slot order.
        for a in (x for x in plan if x.t == t_first):
            if a.kind == "join":
                await _join(clients, api, access, copies[a.avatar], a)
        for c in clients.values():
            await c.flush()
        t0 = time.monotonic()
        if on_start is not None:
            on_start(time.time() - t_first / speed)
        n = 0
        for a in plan:
            if a.t == t_first and a.kind == "join":
                n += 1
                continue
            wait = t0 + (a.t - t_first) / speed - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            creds = copies[a.avatar]
            if a.kind == "join":
                await _join(clients, api, access, creds, a)
            elif a.kind == "leave":
                if a.avatar in clients:
                    await clients.pop(a.avatar).close()
            elif a.avatar in clients:
                clients[a.avatar].set_state(creds.avatar_id, a.fields)
            n += 1
        rest = t0 + (rec.duration - t_first) / speed - time.monotonic()
        if rest > 0:
            await asyncio.sleep(rest)
        for c in clients.values():
            await c.flush()
        return n
    finally:
        for c in clients.values():
            with contextlib.suppress(Exception):
                await c.close()


async def _join(
    clients: dict[str, RoomClient], api: Api, access: RoomAccess, creds: Credentials, a: Action
) -> None:
    c = RoomClient(api, access, [creds])
    c.set_state(creds.avatar_id, a.fields)
    await c.start()
    clients[a.avatar] = c
