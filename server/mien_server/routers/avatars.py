"""/api/avatars: create an avatar from a photo (+ optional pupil positions) or a ``mien fit``
bundle, list, get, delete; its UV set (GET/PUT) and its replaceable images (eyes-closed,
masks, wrinkles). Creating returns the owner token once; changing needs it as a Bearer
token. The face-engine work (``mien_face.fit``, ``images``) runs in worker threads; the
store writes each change in one transaction."""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import Callable
from enum import StrEnum
from pathlib import PurePosixPath
from typing import Annotated, Any, TypeVar

from fastapi import APIRouter, Body, File, Form, Query, Request, Response, UploadFile
from pydantic import ValidationError

from mien_face.avatar_meta import describe, stored_source
from mien_face.errors import BundleError, UVSetError
from mien_face.fit import fit_photo
from mien_face.uvset import UVSet
from mien_protocol.errors import CloseCode
from mien_server import auth
from mien_server.api_models import (
    OWNER_ROUTE,
    Avatar,
    AvatarCreated,
    AvatarList,
    error_responses,
)
from mien_server.deps import ApiKeyGuard, AvatarId, OwnedAvatar, Services, ServicesDep, StoreDep
from mien_server.errors import Gone, NotFound, Unprocessable
from mien_server.routers import images
from mien_server.store import AvatarRecord

router = APIRouter(prefix="/api/avatars", tags=["avatars"])
log = logging.getLogger("mien.server")
T = TypeVar("T")


class ImageName(StrEnum):
    closed = "closed"
    pupil_mask = "pupil_mask"
    hole_mask = "hole_mask"
    wrinkles = "wrinkles"


def avatar_out(rec: AvatarRecord) -> Avatar:
    """The record as the API shows it; ``Gone`` when a stored row cannot be shown (one
    written by an older server that did not check its metadata): log it, never 500."""
    try:
        if rec.problem:
            raise BundleError(rec.problem)
        return Avatar(
            id=rec.id,
            name=rec.name,
            created=rec.created,
            texture_size=rec.texture_size,
            assets=rec.assets(),
            source=stored_source(rec.meta),
        )
    except (BundleError, ValidationError) as e:
        why = str(e) if isinstance(e, BundleError) else describe(e, "stored avatar")
        raise Gone(
            f"avatar {rec.id!r} is stored with metadata this server cannot show ({why}); "
            "its owner can delete it",
            code="unreadable_avatar",
        ) from None


def _usable(rec: AvatarRecord) -> AvatarRecord:
    """``rec``, or ``Gone`` when it is a stored row this server cannot show."""
    avatar_out(rec)
    return rec


def _parse_landmarks(text: str) -> dict[str, Any]:
    try:
        doc = json.loads(text)
    except ValueError as e:
        raise Unprocessable(f"landmarks is not JSON: {e}", code="bad_landmarks") from None
    if not isinstance(doc, dict):
        raise Unprocessable(
            'landmarks must be a JSON object {"name": [x, y]}', code="bad_landmarks"
        )
    return doc


async def _work(services: Services, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    async with services.work_slots:
        return await asyncio.to_thread(fn, *args, **kwargs)


async def _store_new(services: Services, fitted: images.Fitted, name: str) -> AvatarCreated:
    rec, token = await services.store.create_avatar(
        name,
        fitted.files,
        uvset=fitted.uvset,
        meta=fitted.meta,
        texture_size=fitted.texture_size,
        mint_token=lambda avatar_id: auth.owner_token(services.secret, avatar_id),
    )
    return AvatarCreated(**avatar_out(rec).model_dump(), owner_token=token)


@router.post(
    "",
    status_code=201,
    response_model=AvatarCreated,
    dependencies=[ApiKeyGuard],
    responses=error_responses(400, 401, 403, 413, 422),
    summary="Create an avatar from a photo (and optionally its pupil positions)",
)
async def create_avatar(
    services: ServicesDep,
    photo: Annotated[UploadFile, File(description="PNG or JPEG face photo")],
    pupils: Annotated[
        str | None,
        Form(
            description="pupil centres in photo pixels: x1,y1,x2,y2 (left out: found with "
            "the face's other landmarks, and the mesh is fitted to all of them)",
            max_length=200,
        ),
    ] = None,
    nose: Annotated[str | None, Form(description="nose tip: x,y", max_length=100)] = None,
    landmarks: Annotated[
        str | None,
        Form(
            description='corrected landmarks, JSON {"name": [x, y], ...} in photo pixels '
            "(names as POST /api/landmarks gives them); they replace the found ones",
            max_length=8000,
        ),
    ] = None,
    name: Annotated[str, Form(min_length=1, max_length=64)] = "avatar",
    eyes_closed: Annotated[UploadFile | None, File(description="same photo, eyes shut")] = None,
    pupil_mask: Annotated[UploadFile | None, File(description="iris mask, photo size")] = None,
    hole_mask: Annotated[UploadFile | None, File(description="eye-hole mask, photo size")] = None,
    wrinkles: Annotated[UploadFile | None, File(description="skin folds, photo size")] = None,
    mouth_open: Annotated[
        UploadFile | None, File(description="same photo, mouth open (its mouth's inside)")
    ] = None,
) -> AvatarCreated:
    pupil_xy = images.parse_point_list(pupils, 4, "pupils") if pupils else None
    nose_xy = images.parse_point_list(nose, 2, "nose") if nose else None
    points = _parse_landmarks(landmarks) if landmarks else None
    extras: dict[str, bytes] = {}
    for key, up in (
        ("eyes_closed", eyes_closed),
        ("pupil_mask", pupil_mask),
        ("hole_mask", hole_mask),
        ("wrinkles", wrinkles),
        ("mouth_open", mouth_open),
    ):
        if up is not None:
            extras[key] = await up.read()
    data = await photo.read()

    def fit() -> images.Fitted:
        bundle = fit_photo(
            data,
            pupil_xy,
            nose=nose_xy,
            eyes_closed=extras.get("eyes_closed"),
            pupil_mask=extras.get("pupil_mask"),
            hole_mask=extras.get("hole_mask"),
            wrinkles=extras.get("wrinkles"),
            mouth_open=extras.get("mouth_open"),
            name=name,
            max_pixels=services.settings.max_pixels,
            points=points,
        )
        return images.fitted(bundle)

    fitted = await _work(services, fit)
    return await _store_new(services, fitted, name)


@router.post(
    "/bundle",
    status_code=201,
    response_model=AvatarCreated,
    dependencies=[ApiKeyGuard],
    responses=error_responses(400, 401, 403, 413, 422),
    summary="Create an avatar from the files of a `mien fit` bundle",
)
async def create_avatar_from_bundle(
    services: ServicesDep,
    files: Annotated[
        list[UploadFile],
        File(
            description=(
                "the bundle's files, each under its own file name (texture.png, closed.png, "
                "pupil.png, eyeball.png, pupil_mask.png, hole_mask.png, uvset.json, avatar.json, "
                "optionally wrinkles.png, backdrop.png, mouth_open.png)"
            )
        ),
    ],
    name: Annotated[str | None, Form(min_length=1, max_length=64)] = None,
) -> AvatarCreated:
    by_name: dict[str, bytes] = {}
    for up in files:
        fname = PurePosixPath((up.filename or "").replace("\\", "/")).name
        if not fname:
            raise Unprocessable("every bundle file needs a file name", code="bad_bundle")
        if fname in by_name:
            raise Unprocessable(f"bundle file {fname} is given twice", code="bad_bundle")
        by_name[fname] = await up.read()
    fitted = await _work(
        services, images.load_bundle, by_name, name=name, max_pixels=services.settings.max_pixels
    )
    return await _store_new(services, fitted, str(fitted.meta.get("name") or "avatar")[:64])


@router.get("", response_model=AvatarList, responses=error_responses(422))
async def list_avatars(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Annotated[int, Query(ge=0, le=2**31)] = 0,
) -> AvatarList:
    recs = await store.list_avatars(limit=limit, offset=offset)
    out = []
    for r in recs:
        try:
            out.append(avatar_out(r))
        except Gone as e:  # one bad row must not hide everyone else's avatars
            log.warning("GET /api/avatars skips avatar %s: %s", r.id, e.message)
    return AvatarList(avatars=out)


@router.get("/{avatar_id}", response_model=Avatar, responses=error_responses(404, 410, 422))
async def get_avatar(avatar_id: AvatarId, store: StoreDep) -> Avatar:
    rec = await store.get_avatar(avatar_id)
    if rec is None:
        raise NotFound(f"no avatar {avatar_id!r}")
    return avatar_out(rec)


@router.delete(
    "/{avatar_id}",
    status_code=204,
    response_class=Response,
    responses=error_responses(401, 403, 404, 422, described=OWNER_ROUTE),
    summary="Delete an avatar (its owner token)",
)
async def delete_avatar(avatar_id: OwnedAvatar, store: StoreDep, request: Request) -> Response:
    if not await store.delete_avatar(avatar_id):
        raise NotFound(f"no avatar {avatar_id!r}")
    # its live sessions end (close 4404) and their rooms announce the leave
    request.app.state.realtime.end_avatar_everywhere(
        avatar_id, CloseCode.AVATAR_DELETED, f"avatar {avatar_id} was deleted"
    )
    return Response(status_code=204)


@router.get(
    "/{avatar_id}/uvset",
    response_model=dict[str, Any],
    responses=error_responses(404, 410, 422),
    summary="The avatar's fitted UV set",
)
async def get_uvset(avatar_id: AvatarId, store: StoreDep) -> dict[str, Any]:
    rec = await store.get_avatar(avatar_id)
    if rec is None:
        raise NotFound(f"no avatar {avatar_id!r}")
    try:
        UVSet.from_json(_usable(rec).uvset)  # what is served is strict JSON, no NaN
    except UVSetError as e:
        raise Gone(
            f"avatar {avatar_id!r} is stored with a UV set this server cannot serve ({e}); "
            "its owner can replace it (PUT) or delete the avatar",
            code="unreadable_uvset",
        ) from None
    return rec.uvset


@router.put(
    "/{avatar_id}/uvset",
    response_model=dict[str, Any],
    responses=error_responses(400, 401, 403, 404, 410, 413, 422, described=OWNER_ROUTE),
    summary="Replace the UV set (validated against the mesh)",
)
async def put_uvset(
    avatar_id: OwnedAvatar,
    store: StoreDep,
    request: Request,
    uvset: Annotated[dict[str, Any], Body(description="a mien-uvset document")],
) -> dict[str, Any]:
    normalised, data = images.uvset_file(uvset)
    old = await store.get_avatar(avatar_id)
    if old is None:
        raise NotFound(f"no avatar {avatar_id!r}")
    _usable(old)  # its avatar.json is recomposed from the stored meta
    rec = await store.replace_files(avatar_id, {"uvset.json": data}, uvset=normalised)
    if rec is None:
        raise NotFound(f"no avatar {avatar_id!r}")
    # members already in a room with this avatar load its new uvset.json (a new URL)
    request.app.state.realtime.assets_changed_everywhere(avatar_id, rec.assets())
    return rec.uvset


@router.put(
    "/{avatar_id}/images/{image}",
    response_model=Avatar,
    responses=error_responses(400, 401, 403, 404, 410, 413, 422, described=OWNER_ROUTE),
    summary="Replace the eyes-closed image, a mask or the wrinkle image",
)
async def put_image(
    avatar_id: OwnedAvatar,
    image: ImageName,
    services: ServicesDep,
    request: Request,
    file: Annotated[UploadFile, File(description="PNG or JPEG at the texture's size")],
) -> Avatar:
    store = services.store
    rec = await store.get_avatar(avatar_id)
    if rec is None:
        raise NotFound(f"no avatar {avatar_id!r}")
    _usable(rec)
    texture = await store.blob(rec.files["texture.png"])
    if texture is None:
        raise NotFound(f"avatar {avatar_id!r} has lost its texture")
    data = await file.read()
    changed = await _work(
        services,
        images.replace_image,
        image.value,
        data,
        texture_png=texture.data,
        size=rec.texture_size,
        max_pixels=services.settings.max_pixels,
    )
    new = await store.replace_files(avatar_id, changed)
    if new is None:
        raise NotFound(f"no avatar {avatar_id!r}")
    # members already in a room with this avatar load its new image (a new URL)
    request.app.state.realtime.assets_changed_everywhere(avatar_id, new.assets())
    return avatar_out(new)
