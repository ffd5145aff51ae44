"""The contract between the REST side (store) and the realtime side (rooms, websockets):
what the realtime side may ask about rooms and avatars. The store implements it; the
realtime side never queries the database itself."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol


@dataclass(frozen=True, slots=True)
class AvatarInfo:
    id: str
    name: str
    # bundle file name -> content-addressed URL path, e.g. {"texture.png": "/assets/<sha256>"}
    assets: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class RoomInfo:
    id: str
    name: str
    max_members: int
    library_version: str  # expression library version in force for the room


class Directory(Protocol):
    async def room(self, room_id: str) -> RoomInfo | None: ...

    async def avatar(self, avatar_id: str) -> AvatarInfo | None: ...
