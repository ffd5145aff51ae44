"""How a command gets into a room. The server mints a join token for anyone who shows the
room key (``X-Room-Key``) or an invite token; a token that names no avatars makes a viewer
(a recorder or watcher). So a command needs one of, in this order:

1. an invite link as ``--room`` (``http://host:8000/#room=<id>&invite=<token>``, what the
   web client and ``mien bot`` print);
2. ``--key KEY`` or ``--invite TOKEN`` (or ``MIEN_ROOM_KEY`` / ``MIEN_INVITE``);
3. the local room book: when ``mien bot`` creates a room it saves the id, key and invite
   there ($MIEN_ROOMS, else ~/.config/mien/rooms.json, mode 0600), per server, under the
   room's name and id, so ``mien record --room standup`` finds what ``mien bot --room
   standup`` made.

A ``--room`` that is neither a room id on the server nor a name in the book is created
(``mien bot`` only; the server may refuse without an API key)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from mien_client.errors import AccessError, ServerError
from mien_client.rest import Api


@dataclass(frozen=True, slots=True)
class RoomAccess:
    """A room and what mints its join tokens (at least one of ``key`` and ``invite``)."""

    room_id: str
    key: str | None = None
    invite: str | None = None
    invite_url: str | None = None
    created: bool = False


def parse_invite_url(text: str) -> tuple[str, str, str] | None:
    """(server base URL, room id, invite token) from an invite link, else None."""
    parts = urlsplit(text)
    if parts.scheme not in ("http", "https") or not parts.fragment:
        return None
    q = parse_qs(parts.fragment)
    room, invite = q.get("room", [""])[0], q.get("invite", [""])[0]
    if not room or not invite:
        return None
    return f"{parts.scheme}://{parts.netloc}", room, invite


def default_book_path() -> Path:
    env = os.environ.get("MIEN_ROOMS")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(base) / "mien" / "rooms.json"


class RoomBook:
    """Rooms this user made: {server URL: {name or id: {id, key, invite, invite_url}}}."""

    def __init__(self, path: Path | None = None) -> None:
        self.path = path or default_book_path()

    def _load(self) -> dict[str, Any]:
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def get(self, server: str, room: str) -> dict[str, Any] | None:
        entry = self._load().get(server.rstrip("/"), {}).get(room)
        return entry if isinstance(entry, dict) and isinstance(entry.get("id"), str) else None

    def put(self, server: str, name: str, entry: dict[str, Any]) -> None:
        data = self._load()
        rooms = data.setdefault(server.rstrip("/"), {})
        rooms[name] = rooms[entry["id"]] = entry
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + f".{os.getpid()}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=1, sort_keys=True)
        tmp.replace(self.path)


async def resolve(
    api: Api,
    room: str,
    *,
    key: str | None = None,
    invite: str | None = None,
    create: bool = False,
    book: RoomBook | None = None,
) -> RoomAccess:
    """The room ``room`` names (an id, a name from the book, or an invite link) and how
    to join it; creates it when ``create`` and it does not exist."""
    book = book or RoomBook()
    key = key or os.environ.get("MIEN_ROOM_KEY") or None
    invite = invite or os.environ.get("MIEN_INVITE") or None
    link = parse_invite_url(room)
    if link is not None:
        _, room_id, link_invite = link
        return RoomAccess(room_id, key, invite or link_invite, room)
    saved = book.get(api.base_url, room)
    if saved is not None and await api.get_room(saved["id"]) is not None:
        return RoomAccess(
            saved["id"],
            key or saved.get("key"),
            invite or saved.get("invite"),
            saved.get("invite_url"),
        )
    found = await api.get_room(room)
    if found is not None:
        if not (key or invite):
            raise AccessError(
                f"room {room!r} exists on {api.base_url}, but no key or invite is known for "
                "it: pass --key KEY or --invite TOKEN, or its invite link as --room"
            )
        return RoomAccess(room, key, invite)
    if not create:
        raise AccessError(
            f"no room {room!r} on {api.base_url} (and none of that name in {book.path}); "
            "pass a room id with --key or --invite, or an invite link"
        )
    try:
        made = await api.create_room(room[:64])
    except ServerError as e:
        if e.status in (401, 403):
            raise AccessError(
                f"room {room!r} does not exist and this server does not let us create it "
                f"({e.message})"
            ) from None
        raise
    entry = {
        "id": made["id"],
        "name": room,
        "key": made["room_key"],
        "invite": made["invite_token"],
        "invite_url": made["invite_url"],
    }
    book.put(api.base_url, room, entry)
    return RoomAccess(made["id"], made["room_key"], made["invite_token"], made["invite_url"], True)
