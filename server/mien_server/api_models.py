"""The REST API's request and response bodies (pydantic). These are the wire shapes that
OpenAPI publishes; the table models live in ``store.tables`` and never leave the store."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

NAME = Field(min_length=1, max_length=64)


def _integral(value: Any) -> Any:
    # JSON Schema's "integer" is any number with no fraction (128139.0 is one); strict
    # models would refuse it, and a string or a bool stays refused
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


# An integer in a JSON body, as JSON Schema means it (see _integral).
JsonInt = Annotated[int, BeforeValidator(_integral)]
EXPRESSION_NAME = r"^[a-z][a-z0-9_-]{0,31}$"


class ErrorDetail(BaseModel):
    code: str = Field(description="stable machine code, e.g. 'bad_image', 'not_found'")
    message: str = Field(description="what is wrong, for people")


class ErrorResponse(BaseModel):
    error: ErrorDetail


class Health(BaseModel):
    ok: bool


class Ready(BaseModel):
    """/readyz: whether this node takes new clients (a load balancer's health check)."""

    ready: bool
    state: Literal["starting", "serving", "draining", "unavailable"]
    reason: str = Field(description="what the node is doing, e.g. why it is not ready")


class Avatar(BaseModel):
    id: str
    name: str
    created: datetime
    texture_size: tuple[int, int] = Field(description="width, height of texture and masks")
    assets: dict[str, str] = Field(
        description="bundle file name -> content-addressed URL path (/assets/<sha256>)"
    )
    source: dict[str, Any] = Field(default_factory=dict, description="how the fit was made")


class AvatarCreated(Avatar):
    owner_token: str = Field(
        description="drives and edits this avatar; shown once, only its digest is kept"
    )


class AvatarList(BaseModel):
    avatars: list[Avatar]


class ExpressionIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    name: str = Field(pattern=EXPRESSION_NAME, description="new expression's name")
    cues: dict[str, float] = Field(description="existing cue name -> amount (-2..2)", max_length=64)
    swell: float = Field(default=0.0, ge=0.0, le=2.0, description="cheek swell (0..2)")
    wrinkle: float = Field(default=0.0, ge=0.0, le=1.0, description="wrinkle weight (0..1)")


class Library(BaseModel):
    version: str = Field(description="content hash of the library in force")
    names: list[str] = Field(description="expression names in id order")
    custom: list[str] = Field(description="the user-defined expressions among them")
    library: dict[str, Any] = Field(description="the library JSON (expressions.json format)")


class RoomIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    name: str = NAME
    max_members: JsonInt | None = Field(default=None, ge=1, le=255)


class Room(BaseModel):
    id: str
    name: str
    max_members: int
    library_version: str
    created: datetime


class RoomCreated(Room):
    room_key: str = Field(description="mints join tokens (header X-Room-Key); shown once")
    invite_token: str = Field(description="lets anyone mint a join token for their avatars")
    invite_url: str = Field(description="the web client's link: /#room=<id>&invite=<token>")


class Invite(BaseModel):
    invite_token: str
    invite_url: str
    expires: int = Field(description="Unix time the invite stops working")
    jti: str = Field(description="the invite's id: DELETE /api/rooms/{id}/tokens/{jti} revokes it")


class AvatarClaim(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    id: str = Field(min_length=1, max_length=64)
    owner_token: str = Field(min_length=1, max_length=256)


class TokenRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    avatars: list[AvatarClaim] = Field(
        default_factory=list, max_length=255, description="avatars the holder will drive"
    )
    ttl_s: JsonInt | None = Field(
        default=None, ge=1, description="lifetime in seconds, capped by the server"
    )
    invite: str | None = Field(
        default=None, max_length=2048, description="an invite token instead of X-Room-Key"
    )


class JoinToken(BaseModel):
    token: str = Field(description="join token for the websocket (a JWT, protocol/SPEC.md)")
    room: str
    avatars: list[str]
    expires: int = Field(description="Unix time the token stops working")
    jti: str = Field(description="the token's id: DELETE /api/rooms/{id}/tokens/{jti} revokes it")


class Revoked(BaseModel):
    room: str
    jti: str | None = Field(description="the revoked token's id; null: every token of the room")
    not_before: float | None = Field(
        description="Unix time: the room's tokens issued before it are refused (null: one token)"
    )
    sessions_closed: int = Field(
        description="live sessions this node closed (4001); other nodes close theirs within "
        "MIEN_REVOCATION_POLL_S"
    )


_ERROR_DESCRIPTIONS = {
    400: "The request cannot be understood",
    401: "A credential is missing",
    403: "The credential given does not allow this",
    404: "No such resource",
    409: "That name already exists",
    410: "A stored record that cannot be read (its owner may delete it)",
    413: "The body is over the upload cap",
    422: "Well-formed but invalid; the message names the problem",
}


# What the credential statuses mean on the routes an avatar's owner token opens (the
# credential is checked before the avatar is looked up; deps.check_owner).
OWNER_ROUTE = {
    401: "No owner token (code owner_token_required), or a bearer token without an owner "
    "token's form (bad_owner_token); checked before the avatar is looked up, so 401 "
    "whatever the id",
    403: "Not this avatar's owner token (not_owner), whether or not the avatar exists",
    404: "No such avatar, told to the holder of its own owner token (one this server bound "
    "to the id), e.g. deleting it twice; any other token gets 403",
}
# ... and on those the room key opens.
ROOM_KEY_ROUTE = {
    401: "No X-Room-Key (room_key_required); checked before the room is looked up",
    403: "Not this room's key (bad_room_key)",
    404: "No such room (with a room key given)",
}


def error_responses(
    *statuses: int, described: dict[int, str] | None = None
) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses=`` for the error statuses a route may answer; ``described``
    says what some of them mean on this route."""
    text = {**_ERROR_DESCRIPTIONS, **(described or {})}
    return {s: {"model": ErrorResponse, "description": text[s]} for s in statuses}
