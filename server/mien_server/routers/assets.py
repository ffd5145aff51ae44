"""/assets/{sha256}: content-addressed bytes of avatar files, and of avatars' v5 asset
manifests (their {name: url} maps, which v5 Rosters name). The hash is the URL and the
ETag, so a response never changes: cacheable forever, 304 on a matching If-None-Match."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Path, Response

from mien_server.api_models import error_responses
from mien_server.deps import StoreDep
from mien_server.errors import NotFound

router = APIRouter(tags=["assets"])

IMMUTABLE = "public, max-age=31536000, immutable"


def _matches(if_none_match: str, etag: str) -> bool:
    for tag in if_none_match.split(","):
        tag = tag.strip()
        if tag == "*" or tag.removeprefix("W/") == etag:
            return True
    return False


@router.get(
    "/assets/{sha256}",
    response_class=Response,
    responses={
        200: {
            "description": "The file's bytes",
            "content": {
                "image/png": {},
                "application/json": {},
                "image/jpeg": {},
                "application/octet-stream": {},
            },
        },
        304: {"description": "Not modified (the If-None-Match tag matches)"},
        **error_responses(404, 422),
    },
    summary="A content-addressed avatar file",
)
async def get_asset(
    sha256: Annotated[str, Path(pattern=r"^[0-9a-f]{64}$", description="SHA-256, hex")],
    store: StoreDep,
    if_none_match: Annotated[str | None, Header(max_length=4096)] = None,
) -> Response:
    etag = f'"{sha256}"'
    headers = {"ETag": etag, "Cache-Control": IMMUTABLE}
    if if_none_match is not None and _matches(if_none_match, etag):
        # Content-addressed: a cached copy is right whether or not it is still stored.
        return Response(status_code=304, headers=headers)
    blob = await store.blob(sha256)
    if blob is None:
        raise NotFound(f"no asset {sha256}")
    return Response(blob.data, media_type=blob.media_type, headers=headers)
