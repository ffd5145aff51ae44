"""/api/expressions: the server-wide expression library (the shipped one plus the
user-defined expressions, each a new combination of existing cues) and its version.

A user-defined expression belongs to the avatar whose owner token added it
(``Authorization: Bearer <owner_token>``): each avatar may own
``MIEN_MAX_EXPRESSIONS_PER_OWNER`` of them (the library holds 256 in all), only its owner
deletes one, and deleting the avatar deletes them. With ``MIEN_API_KEY`` set, the
operator's ``X-API-Key`` may delete any (also those stored before expressions had
owners)."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import APIRouter, Path, Request, Security
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from mien_face.expressions import BUILTIN, ExpressionLibrary
from mien_server.api_models import EXPRESSION_NAME, ExpressionIn, Library, error_responses
from mien_server.deps import ApiKeyGuard, OwnerToken, ServicesDep, StoreDep, bearer_owner_token
from mien_server.errors import Forbidden, NotFound
from mien_server.store import Store

router = APIRouter(prefix="/api/expressions", tags=["expressions"])

_maybe_bearer = HTTPBearer(
    auto_error=False, scheme_name="OwnerToken", description="the avatar's owner token"
)


_ADD = {
    401: "No X-API-Key when the server has one (api_key_required); no owner token "
    "(owner_token_required) or a bearer token without an owner token's form (bad_owner_token)",
    403: "Not this server's X-API-Key (bad_api_key), or a bearer token that is no avatar's "
    "owner token (not_owner)",
}
_DELETE = {
    401: "Neither the operator's X-API-Key nor an owner token (owner_token_required), or a "
    "bearer token without an owner token's form (bad_owner_token); checked before the "
    "expression is looked up",
    403: "A bearer token that is no avatar's owner token, or another avatar's expression "
    "(not_owner); a shipped expression (builtin)",
    404: "No such user-defined expression (to its owner or the operator)",
}


def library_out(lib: ExpressionLibrary, custom: list[str]) -> Library:
    return Library(version=lib.version, names=list(lib.names), custom=custom, library=lib.raw)


async def _owner(store: Store, token: str) -> str:
    avatar_id = await store.avatar_of_token(token)
    if avatar_id is None:
        raise Forbidden(
            "that bearer token is no avatar's owner token; expressions belong to an avatar",
            code="not_owner",
        )
    return avatar_id


@router.get("", response_model=Library)
async def get_library(store: StoreDep) -> Library:
    return library_out(await store.library(), await store.custom_expressions())


@router.post(
    "",
    status_code=201,
    response_model=Library,
    dependencies=[ApiKeyGuard],
    responses=error_responses(400, 401, 403, 409, 413, 422, described=_ADD),
    summary="Add an expression made of existing cues (owned by the bearer's avatar)",
)
async def add_expression(body: ExpressionIn, token: OwnerToken, services: ServicesDep) -> Library:
    store = services.store
    owner = await _owner(store, token)
    lib = await store.add_expression(
        body.name,
        dict(body.cues),
        swell=body.swell,
        wrinkle=body.wrinkle,
        owner=owner,
        quota=services.settings.max_expressions_per_owner,
    )
    return library_out(lib, await store.custom_expressions())


@router.delete(
    "/{name}",
    response_model=Library,
    responses=error_responses(401, 403, 404, 422, described=_DELETE),
    summary="Delete a user-defined expression (its avatar's owner token, or X-API-Key)",
)
async def delete_expression(
    name: Annotated[str, Path(pattern=EXPRESSION_NAME, description="the expression's name")],
    services: ServicesDep,
    request: Request,
    creds: Annotated[HTTPAuthorizationCredentials | None, Security(_maybe_bearer)],
) -> Library:
    store = services.store
    # the operator (X-API-Key, when the server has one) may delete any expression; read
    # from the request, as most callers send none (an owner token instead)
    key = services.settings.api_key
    given = request.headers.get("x-api-key", "")
    operator = bool(key and given) and hmac.compare_digest(given.encode(), (key or "").encode())
    owner: str | None = None
    if not operator:
        # none, or one without an owner token's form: 401 (before the name is looked up)
        owner = await _owner(store, bearer_owner_token(creds))
    if name in BUILTIN:
        raise Forbidden(f"{name!r} is a shipped expression; it cannot be deleted", code="builtin")
    outcome = await store.delete_expression(name, owner)
    if outcome == "missing":
        raise NotFound(f"no expression {name!r}")
    if outcome == "not_owner":
        raise Forbidden(
            f"expression {name!r} belongs to another avatar; only its owner token deletes it",
            code="not_owner",
        )
    return library_out(await store.library(), await store.custom_expressions())
