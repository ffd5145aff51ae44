"""FastAPI dependencies as typed aliases: the app's services (settings, store, secret),
the credentials a request may carry (owner token as a Bearer token, ``X-API-Key``,
``X-Room-Key``), and the checks built on them. Routes declare what they need through
these; none of them queries the database itself. Owner-only routes check the credential
before the resource: a missing or malformed one is 401 whatever the id, a wrong one 403
whether or not the avatar exists (``check_owner``)."""

from __future__ import annotations

import asyncio
import hmac
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Path, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from mien_server import auth
from mien_server.errors import Forbidden, NotFound, Unauthorized
from mien_server.settings import Settings
from mien_server.store import Store

AVATAR_ID = r"^[A-Za-z0-9_-]{1,32}$"


@dataclass(frozen=True, slots=True)
class Services:
    settings: Settings  # its .secret is always set (resolved by create_app)
    store: Store
    # Fits and re-encodes are CPU-heavy and run in worker threads; this bounds how many
    # run at once (and so the memory they hold).
    work_slots: asyncio.Semaphore

    @property
    def secret(self) -> str:
        assert self.settings.secret is not None
        return self.settings.secret

    @property
    def tokens(self) -> auth.Tokens:
        """Signs and checks join and invite tokens (JWTs) as configured."""
        return auth.Tokens.from_settings(self.settings)


def get_services(request: Request) -> Services:
    services: Services = request.app.state.services
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_store(services: ServicesDep) -> Store:
    return services.store


StoreDep = Annotated[Store, Depends(get_store)]

_bearer = HTTPBearer(
    auto_error=False, scheme_name="OwnerToken", description="the avatar's owner token"
)
_api_key = APIKeyHeader(
    name="X-API-Key",
    auto_error=False,
    scheme_name="ApiKey",
    description="needed to create when MIEN_API_KEY is set",
)
_room_key = APIKeyHeader(
    name="X-Room-Key", auto_error=False, scheme_name="RoomKey", description="the room's key"
)


def bearer_owner_token(creds: HTTPAuthorizationCredentials | None) -> str:
    """The Bearer token of an owner-only route, checked for form before anything is
    looked up: none, or one without an owner token's form, is 401 whatever the id."""
    if creds is None or not creds.credentials:
        raise Unauthorized(
            "this needs the avatar's owner token: 'Authorization: Bearer <owner_token>'",
            code="owner_token_required",
        )
    if not auth.owner_token_well_formed(creds.credentials):
        raise Unauthorized(
            "that bearer token is not an owner token (the owner_token an avatar's creation "
            "returned): 'Authorization: Bearer <owner_token>'",
            code="bad_owner_token",
        )
    return creds.credentials


def _owner_token(
    creds: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)],
) -> str:
    return bearer_owner_token(creds)


OwnerToken = Annotated[str, Depends(_owner_token)]
AvatarId = Annotated[str, Path(pattern=AVATAR_ID, description="avatar id")]
RoomId = Annotated[str, Path(pattern=AVATAR_ID, description="room id")]
RoomKey = Annotated[str | None, Security(_room_key)]


async def check_owner(services: Services, avatar_id: str, token: str) -> None:
    """Pass when ``token`` is the owner token of ``avatar_id``. Otherwise 403 not_owner,
    whether or not the avatar exists, except to the holder of a token this server bound
    to that id (auth.owner_token): it learns the avatar is gone (404)."""
    match = (
        await services.store.owner_matches(avatar_id, token)
        if auth.owner_token_well_formed(token)
        else False
    )
    if match:
        return
    if match is None and auth.owner_token_bound(services.secret, avatar_id, token):
        raise NotFound(f"no avatar {avatar_id!r} (that is its owner token: it was deleted)")
    raise Forbidden(f"that is not the owner token of avatar {avatar_id!r}", code="not_owner")


async def _owned_avatar(avatar_id: AvatarId, token: OwnerToken, services: ServicesDep) -> str:
    await check_owner(services, avatar_id, token)
    return avatar_id


OwnedAvatar = Annotated[str, Depends(_owned_avatar)]


def _check_api_key(services: ServicesDep, key: Annotated[str | None, Security(_api_key)]) -> None:
    want = services.settings.api_key
    if not want:
        return
    if not key:
        raise Unauthorized(
            "this server needs header 'X-API-Key' to create", code="api_key_required"
        )
    if not hmac.compare_digest(key.encode(), want.encode()):
        raise Forbidden("the X-API-Key is not this server's key", code="bad_api_key")


# Use as ``dependencies=[ApiKeyGuard]`` on routes that create.
ApiKeyGuard = Depends(_check_api_key)
