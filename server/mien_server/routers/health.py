"""/healthz (liveness: the store answers a SELECT 1), /readyz (readiness: 503 while
starting, draining after SIGTERM, or when the store does not answer; see drain.py) and
/metrics (Prometheus text, from the realtime side when it is loaded)."""

from __future__ import annotations

import logging

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse

from mien_server.api_models import Health, Ready
from mien_server.deps import StoreDep
from mien_server.drain import Readiness

log = logging.getLogger("mien.server")

router = APIRouter(tags=["health"])

PROMETHEUS = "text/plain; version=0.0.4; charset=utf-8"


@router.get("/healthz", response_model=Health)
async def healthz(store: StoreDep) -> Health:
    await store.ping()
    return Health(ok=True)


@router.get(
    "/readyz",
    response_model=Ready,
    responses={
        503: {
            "model": Ready,
            "description": "not ready: starting, draining (after SIGTERM), or the store "
            "does not answer; send new clients elsewhere",
        }
    },
)
async def readyz(request: Request, store: StoreDep) -> JSONResponse:
    readiness: Readiness | None = getattr(request.app.state, "readiness", None)
    if readiness is None or not readiness.ready:
        body = Ready(
            ready=False,
            state=readiness.state if readiness is not None else "starting",
            reason=readiness.reason if readiness is not None else "starting",
        )
        return JSONResponse(body.model_dump(), status_code=503)
    try:
        await store.ping()
    except Exception as e:  # the database is down or unreachable: not ready, still alive
        log.warning("readyz: the store does not answer: %s", e)
        body = Ready(ready=False, state="unavailable", reason=f"the store does not answer: {e}")
        return JSONResponse(body.model_dump(), status_code=503)
    return JSONResponse(Ready(ready=True, state="serving", reason=readiness.reason).model_dump())


@router.get(
    "/metrics",
    response_class=Response,
    responses={
        200: {
            "description": "Prometheus text format",
            "content": {"text/plain": {"schema": {"type": "string"}}},
        }
    },
)
async def metrics(request: Request) -> Response:
    rt = getattr(request.app.state, "realtime", None)
    body = rt.metrics_text() if rt is not None else b"# realtime part not loaded\n"
    return Response(body, media_type=PROMETHEUS)
