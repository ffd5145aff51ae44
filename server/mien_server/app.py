"""``create_app(settings)``: the FastAPI application. Building it resolves the token secret
(``settings.secret`` or a random one kept in ``data_dir/secret``, mode 0600) and wires the
routers, error handlers, upload cap and static files; the lifespan opens the store
(migrating it to head) and starts and stops the realtime part. Nothing connects at
import or at construction."""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import logging
import os
import re
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send

import mien_face.render
from mien_face.errors import FaceError
from mien_protocol.data import face_dir
from mien_server import auth, openapi_doc
from mien_server.deps import Services
from mien_server.drain import Readiness
from mien_server.errors import STATUS_CODES, BodyTooLarge, MienError
from mien_server.forwarded import ForwardedHeaders, TrustedProxies
from mien_server.realtime import Realtime
from mien_server.routers import assets, avatars, expressions, health, landmarks, rooms
from mien_server.settings import Settings
from mien_server.store import Store

log = logging.getLogger("mien.server")


def web_client_dir() -> Path | None:
    """The browser client's folder: the data package ``mien_web`` (client_web/ in the
    repository, mien_web/ in an installed wheel), found like any installed package, so a
    wheel serves the same files as a checkout; None when it is not installed. Looked up
    by spec, not importlib.resources: on 3.11 an editable install's namespace path holds
    a path-hook entry that resources cannot read."""
    spec = importlib.util.find_spec("mien_web")
    for entry in (spec.submodule_search_locations or []) if spec else []:
        if (Path(entry) / "index.html").is_file():
            return Path(entry)
    return None


CLIENT_DIR = web_client_dir()
# The browser's face tracker, from npm (package.json at the repository root, `npm ci` in
# make's setup step): only these folders are served, at /vendor/<name>/, and only if installed.
NODE_MODULES = Path(
    os.environ.get(
        "MIEN_NODE_MODULES",
        str((CLIENT_DIR.parent if CLIENT_DIR else Path.cwd()) / "node_modules"),
    )
)
VENDOR = {
    "human/dist": "@vladmandic/human/dist",
    "human/models": "@vladmandic/human/models",
    "tfjs-wasm": "@tensorflow/tfjs-backend-wasm/dist",  # the WebAssembly backend's binaries
}
VENDOR_MISSING = (
    "camera tracking is not installed on this server: run `npm ci` in mien's checkout "
    "(make does it) to get @vladmandic/human"
)
SHADER_DIR = Path(mien_face.render.__file__).resolve().parent / "shaders"
WORK_SLOTS = 2  # concurrent fits / re-encodes (each holds a few tens of MB)
FACE_ERROR_STATUS = {"duplicate": 409}


def resolve_secret(settings: Settings) -> Settings:
    """Settings with ``secret`` set: the configured one, else data_dir/secret (made once,
    0600, never rewritten)."""
    if settings.secret:
        if len(settings.secret.encode()) < 32:
            log.warning("MIEN_SECRET is under 32 bytes: RFC 7518 wants 32+ for HS256 tokens")
        return settings
    path = settings.data_dir / "secret"
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        secret = path.read_text().strip()
    else:
        secret = auth.new_secret() + auth.new_secret()
        with os.fdopen(fd, "w") as f:
            f.write(secret + "\n")
            f.flush()
            os.fsync(f.fileno())
    if not secret:
        raise ValueError(f"{path} is empty; delete it to make a new secret")
    return settings.model_copy(update={"secret": secret})


def error_body(code: str, message: str) -> dict[str, Any]:
    return {"error": {"code": code, "message": message}}


def _error(
    status: int, code: str, message: str, headers: dict[str, str] | None = None
) -> JSONResponse:
    return JSONResponse(error_body(code, message), status_code=status, headers=headers)


class BodyLimit:
    """Refuse bodies over ``limit`` bytes: at once when Content-Length says so, else as
    soon as the streamed body passes it (never buffering more than the cap)."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.limit:
            # uvicorn reads and discards the unread body after the response, so the
            # client sees this 413 rather than a reset connection.
            resp = _error(
                413,
                "too_large",
                f"the request body is {int(length)} bytes; the upload cap is {self.limit}",
            )
            await resp(scope, receive, send)
            return
        seen = 0

        async def counted() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise BodyTooLarge(self.limit)
            return message

        await self.app(scope, counted, send)


class NoCacheFiles(StaticFiles):
    """Static files that a browser must revalidate (they change with the code)."""

    def file_response(self, *args: Any, **kwargs: Any) -> Any:
        resp = super().file_response(*args, **kwargs)
        resp.headers["Cache-Control"] = "no-cache"
        return resp


def allowed_methods(app: FastAPI, path: str) -> str:
    """Every method served at this URL, from the OpenAPI paths (Starlette's 405 names only
    the first route that matches). A literal path beats a template: /api/avatars/bundle
    is the bundle upload, not an avatar called 'bundle'."""
    literal: set[str] = set()
    templated: set[str] = set()
    for template, item in app.openapi()["paths"].items():
        pattern = re.sub(r"\\\{[^}]*\\\}", "[^/]+", re.escape(template))
        if re.fullmatch(pattern, path):
            (templated if "{" in template else literal).update(m.upper() for m in item)
    methods = literal or templated
    if "GET" in methods:
        methods.add("HEAD")
    return ", ".join(sorted(methods))


def _install_error_handlers(app: FastAPI) -> None:
    async def mien_error(_r: Request, exc: Exception) -> JSONResponse:
        # the one conversion of a server error to an HTTP response (errors.py)
        assert isinstance(exc, MienError)
        return _error(exc.http_status, exc.code, exc.message)

    async def face_error(_r: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, FaceError)
        return _error(FACE_ERROR_STATUS.get(exc.code, 422), exc.code, str(exc))

    async def http_error(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, StarletteHTTPException)
        code = STATUS_CODES.get(exc.status_code, "http_error")
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            # Static files (no OpenAPI path) answer GET and HEAD.
            headers["Allow"] = allowed_methods(app, request.url.path) or "GET, HEAD"
        return _error(exc.status_code, code, str(exc.detail), headers=headers)

    async def validation_error(_r: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        parts = []
        for err in exc.errors()[:5]:
            loc = ".".join(str(p) for p in err.get("loc", ()))
            parts.append(f"{loc}: {err.get('msg', 'invalid')}")
        return _error(422, "invalid_request", "; ".join(parts) or "invalid request")

    app.add_exception_handler(MienError, mien_error)
    app.add_exception_handler(FaceError, face_error)
    app.add_exception_handler(StarletteHTTPException, http_error)
    app.add_exception_handler(RequestValidationError, validation_error)


def create_app(settings: Settings) -> FastAPI:
    settings = resolve_secret(settings)
    store = Store(settings.db_url())
    rt = Realtime(settings, store)

    readiness = Readiness()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await store.open()
        try:
            await rt.start()
            try:
                readiness.set("serving", "serving")
                yield
            finally:
                if readiness.state != "draining":
                    readiness.set("draining", "shutting down")
                await rt.stop()
        finally:
            await store.close()

    app = FastAPI(
        title="mien",
        version="1",
        summary="Avatar-expression server: avatars and their assets over REST, room state "
        "over websockets",
        lifespan=lifespan,
    )
    openapi_doc.install(app, settings)  # security as configured, links (openapi_doc.py)
    app.state.services = Services(
        settings=settings, store=store, work_slots=asyncio.Semaphore(WORK_SLOTS)
    )
    app.state.realtime = rt
    app.state.readiness = readiness
    _install_error_handlers(app)
    for r in (
        health.router,
        avatars.router,
        assets.router,
        expressions.router,
        rooms.router,
        landmarks.router,
    ):
        app.include_router(r)
    app.include_router(rt.router)
    app.mount("/protocol/face", NoCacheFiles(directory=face_dir()), name="protocol")
    app.mount("/shaders", NoCacheFiles(directory=SHADER_DIR), name="shaders")
    for url, folder in VENDOR.items():
        if (NODE_MODULES / folder).is_dir():
            app.mount(f"/vendor/{url}", StaticFiles(directory=NODE_MODULES / folder))

    @app.api_route(
        "/api/{rest:path}",
        methods=["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"],
        include_in_schema=False,
    )
    async def api_unrouted(request: Request, rest: str) -> JSONResponse:
        # An /api URL no route took for this method: without this, a GET of a POST-only
        # route (/api/landmarks) fell through to the web client's files and answered 404.
        allowed = allowed_methods(app, request.url.path)
        if allowed:
            return _error(405, "method_not_allowed", "Method Not Allowed", {"Allow": allowed})
        return _error(404, "not_found", "Not Found")

    @app.get("/vendor/{rest:path}", include_in_schema=False)
    async def vendor_missing(rest: str) -> JSONResponse:
        # reached only when the mounts above are absent (or the file is not one of theirs)
        return _error(404, "not_found", VENDOR_MISSING)

    if CLIENT_DIR is not None:
        app.mount("/", NoCacheFiles(directory=CLIENT_DIR, html=True), name="client")
    else:
        log.warning("the web client (package mien_web) is not installed: / serves nothing")
    app.add_middleware(BodyLimit, limit=settings.max_upload_bytes)
    # outermost: the client is the forwarded one only from MIEN_TRUSTED_PROXIES
    app.add_middleware(ForwardedHeaders, trusted=TrustedProxies.parse(settings.trusted_proxies))
    return app
