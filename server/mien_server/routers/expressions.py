"""/api/expressions: the server-wide expression library (the shipped one plus the
user-defined expressions, each a new combination of existing cues) and its version."""

from __future__ import annotations

from fastapi import APIRouter

from mien_face.expressions import ExpressionLibrary
from mien_server.api_models import ExpressionIn, Library, error_responses
from mien_server.deps import ApiKeyGuard, StoreDep

router = APIRouter(prefix="/api/expressions", tags=["expressions"])


def library_out(lib: ExpressionLibrary, custom: list[str]) -> Library:
    return Library(version=lib.version, names=list(lib.names), custom=custom, library=lib.raw)


@router.get("", response_model=Library)
async def get_library(store: StoreDep) -> Library:
    return library_out(await store.library(), await store.custom_expressions())


@router.post(
    "",
    status_code=201,
    response_model=Library,
    dependencies=[ApiKeyGuard],
    responses=error_responses(400, 401, 403, 409, 413, 422),
    summary="Add an expression made of existing cues",
)
async def add_expression(body: ExpressionIn, store: StoreDep) -> Library:
    lib = await store.add_expression(
        body.name, dict(body.cues), swell=body.swell, wrinkle=body.wrinkle
    )
    return library_out(lib, await store.custom_expressions())
