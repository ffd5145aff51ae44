"""/healthz (the store answers a SELECT 1) and /metrics (Prometheus text, from the
realtime side when it is loaded)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from mien_server.api_models import Health
from mien_server.deps import StoreDep

router = APIRouter(tags=["health"])

PROMETHEUS = "text/plain; version=0.0.4; charset=utf-8"


@router.get("/healthz", response_model=Health)
async def healthz(store: StoreDep) -> Health:
    await store.ping()
    return Health(ok=True)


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
