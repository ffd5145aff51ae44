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


@dataclass(frozen=True, slots=True)
class Revocation:
    """A revoked token (``jti``), or every token of the room issued before
    ``not_before`` (Unix seconds; ``jti`` None). ``id`` orders revocations."""

    id: int
    room_id: str
    jti: str | None
    not_before: float | None

    def refuses(self, room_id: str, jti: str, issued_at: float) -> bool:
        if self.room_id != room_id:
            return False
        if self.jti is not None:
            return self.jti == jti
        return self.not_before is not None and issued_at < self.not_before


class Directory(Protocol):
    async def room(self, room_id: str) -> RoomInfo | None: ...

    async def avatar(self, avatar_id: str) -> AvatarInfo | None: ...

    async def put_manifest(self, avatar_id: str, assets: dict[str, str]) -> str | None:
        """Make sure the v5 manifest of the avatar's ``assets`` is stored and served at
        its URL (``mien_protocol.manifest.manifest_url(assets)``, which it returns;
        None when there is nothing to store). Idempotent: every node that seats the
        avatar may ask."""
        ...

    async def token_refusal(self, room_id: str, jti: str, issued_at: float) -> str | None:
        """Why the token (room, jti, iat) is revoked, or None when it is not."""
        ...

    async def revocations_since(self, cursor: int | None) -> tuple[int, list[Revocation]]:
        """Revocations made after ``cursor`` and the new cursor (None: the cursor now)."""
        ...
