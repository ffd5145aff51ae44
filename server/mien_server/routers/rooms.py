"""/api/rooms: create (returns the room key once and an invite link), list, get; mint
invites (room key) and join tokens (room key or invite). A join token names the room and
only those avatars whose owner tokens were presented; the websocket accepts nothing else.

    room key  --POST /api/rooms/{id}/invites-->  invite token (in the link /#room=&invite=)
    room key or invite + owner tokens  --POST /api/rooms/{id}/tokens-->  join token
    room key  --DELETE /api/rooms/{id}/tokens/{jti}-->  that token (join or invite) revoked
    room key  --DELETE /api/rooms/{id}/tokens-->  every token of the room issued until now revoked

Tokens are JWTs (auth.py); revocations are rows in the store, so they survive a restart
and every node sees them: a revoked token is refused at join and when minting, and its
live sessions are closed (4001) — on this node at once, on others within
``revocation_poll_s``.
"""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request

from mien_server import auth
from mien_server.api_models import (
    ROOM_KEY_ROUTE,
    Invite,
    JoinToken,
    Revoked,
    Room,
    RoomCreated,
    RoomIn,
    TokenRequest,
    error_responses,
)
from mien_server.deps import (
    ApiKeyGuard,
    RoomId,
    RoomKey,
    Services,
    ServicesDep,
    StoreDep,
    check_owner,
)
from mien_server.errors import Forbidden, NotFound, TokenError, Unauthorized
from mien_server.store import RoomRecord

router = APIRouter(prefix="/api/rooms", tags=["rooms"])

INVITE_TTL_S = 7 * 24 * 3600
JTI = r"^[A-Za-z0-9._~-]{1,64}$"
JOIN_TOKEN_ROUTE = {
    401: "Neither a room key (X-Room-Key) nor an invite (body 'invite'): room_key_required",
    403: "Not this room's key (bad_room_key); an invite refused (invite_bad_token, "
    "invite_expired, invite_wrong_room, invite_revoked, ...); or an avatar claim whose "
    "owner_token is not that avatar's (not_owner), whether or not the avatar exists",
    404: "No such room (given a room key, or an invite for another room), or an avatar "
    "claim's own owner token (one this server bound to its id) for an avatar since deleted",
}


def invite_link(services: Services, room_id: str, token: str) -> str:
    return f"{services.settings.base_url()}/#room={room_id}&invite={token}"


def make_invite(services: Services, room_id: str, now: float | None = None) -> Invite:
    now = time.time() if now is None else now
    jti = auth.new_jti()
    token = services.tokens.sign("invite", room_id, ttl_s=INVITE_TTL_S, now=now, jti=jti)
    return Invite(
        invite_token=token,
        invite_url=invite_link(services, room_id, token),
        expires=int(now + INVITE_TTL_S),
        jti=jti,
    )


async def _room_out(services: Services, rec: RoomRecord) -> Room:
    lib = await services.store.library()
    return Room(
        id=rec.id,
        name=rec.name,
        max_members=rec.max_members,
        library_version=lib.version,
        created=rec.created,
    )


@router.post(
    "",
    status_code=201,
    response_model=RoomCreated,
    dependencies=[ApiKeyGuard],
    responses=error_responses(400, 401, 403, 413, 422),
)
async def create_room(body: RoomIn, services: ServicesDep) -> RoomCreated:
    cap = services.settings.max_members_per_room
    rec, key = await services.store.create_room(body.name, min(body.max_members or cap, cap))
    inv = make_invite(services, rec.id)
    return RoomCreated(
        **(await _room_out(services, rec)).model_dump(),
        room_key=key,
        invite_token=inv.invite_token,
        invite_url=inv.invite_url,
    )


@router.get("", response_model=list[Room], responses=error_responses(422))
async def list_rooms(
    services: ServicesDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Annotated[int, Query(ge=0, le=2**31)] = 0,
) -> list[Room]:
    recs = await services.store.list_rooms(limit=limit, offset=offset)
    return [await _room_out(services, r) for r in recs]


@router.get("/{room_id}", response_model=Room, responses=error_responses(404, 422))
async def get_room(room_id: RoomId, services: ServicesDep) -> Room:
    rec = await services.store.get_room(room_id)
    if rec is None:
        raise NotFound(f"no room {room_id!r}")
    return await _room_out(services, rec)


async def _check_room_key(store: StoreDep, room_id: str, key: str | None) -> None:
    # the credential first: none is 401 whatever the id
    if not key:
        raise Unauthorized(
            "this needs the room key in header 'X-Room-Key'", code="room_key_required"
        )
    if await store.get_room(room_id) is None:
        raise NotFound(f"no room {room_id!r}")
    if not await store.room_key_matches(room_id, key):
        raise Forbidden(f"that is not the key of room {room_id!r}", code="bad_room_key")


@router.post(
    "/{room_id}/invites",
    status_code=201,
    response_model=Invite,
    responses=error_responses(401, 403, 404, 422, described=ROOM_KEY_ROUTE),
    summary="Mint an invite link",
)
async def create_invite(room_id: RoomId, services: ServicesDep, room_key: RoomKey = None) -> Invite:
    await _check_room_key(services.store, room_id, room_key)
    return make_invite(services, room_id)


@router.post(
    "/{room_id}/tokens",
    status_code=201,
    response_model=JoinToken,
    responses=error_responses(400, 401, 403, 404, 413, 422, described=JOIN_TOKEN_ROUTE),
    summary="Mint a join token for the avatars whose owner tokens are given",
)
async def create_join_token(
    room_id: RoomId, body: TokenRequest, services: ServicesDep, room_key: RoomKey = None
) -> JoinToken:
    store = services.store
    if room_key:
        await _check_room_key(store, room_id, room_key)
    elif body.invite:
        try:
            claims = services.tokens.verify(body.invite, kind="invite")
        except TokenError as e:
            raise Forbidden(f"invite: {e}", code=f"invite_{e.code}") from None
        if claims.room != room_id:
            # a good invite with a mangled room id in the link: say the room is not there
            if await store.get_room(room_id) is None:
                raise NotFound(f"no room {room_id!r}")
            raise Forbidden(
                f"the invite is for room {claims.room!r}, not {room_id!r}", code="invite_wrong_room"
            )
        why = await store.token_refusal(room_id, claims.jti, claims.issued_at)
        if why is not None:
            raise Forbidden(f"invite: {why}", code="invite_revoked")
        if await store.get_room(room_id) is None:
            raise NotFound(f"no room {room_id!r}")
    else:
        raise Unauthorized(
            "this needs the room key (header 'X-Room-Key') or an invite token (body 'invite')",
            code="room_key_required",
        )
    ids: list[str] = []
    for claim in body.avatars:
        # 403 not_owner for a token that is not the avatar's, whether or not it exists;
        # 404 only to the holder of its own (bound) owner token once it is deleted
        await check_owner(services, claim.id, claim.owner_token)
        if claim.id not in ids:
            ids.append(claim.id)
    cap = services.settings.join_token_ttl_s
    ttl = min(body.ttl_s or cap, cap)
    now = time.time()
    jti = auth.new_jti()
    token = services.tokens.sign("join", room_id, ids, ttl_s=ttl, now=now, jti=jti)
    return JoinToken(token=token, room=room_id, avatars=ids, expires=int(now + ttl), jti=jti)


@router.delete(
    "/{room_id}/tokens/{jti}",
    response_model=Revoked,
    responses=error_responses(401, 403, 404, 422, described=ROOM_KEY_ROUTE),
    summary="Revoke one join or invite token of the room (by its jti)",
)
async def revoke_token(
    room_id: RoomId,
    jti: Annotated[str, Path(pattern=JTI, description="the token's jti claim")],
    services: ServicesDep,
    request: Request,
    room_key: RoomKey = None,
) -> Revoked:
    await _check_room_key(services.store, room_id, room_key)
    rev = await services.store.revoke_token(
        room_id, jti, keep_s=services.settings.jwt_max_lifetime_s
    )
    closed = request.app.state.realtime.revoked(rev)
    return Revoked(room=room_id, jti=jti, not_before=None, sessions_closed=closed)


@router.delete(
    "/{room_id}/tokens",
    response_model=Revoked,
    responses=error_responses(401, 403, 404, 422, described=ROOM_KEY_ROUTE),
    summary="Revoke every join and invite token of the room issued until now",
)
async def revoke_room_tokens(
    room_id: RoomId, services: ServicesDep, request: Request, room_key: RoomKey = None
) -> Revoked:
    await _check_room_key(services.store, room_id, room_key)
    rev = await services.store.revoke_room_tokens(
        room_id, keep_s=services.settings.jwt_max_lifetime_s
    )
    closed = request.app.state.realtime.revoked(rev)
    return Revoked(room=room_id, jti=None, not_before=rev.not_before, sessions_closed=closed)
