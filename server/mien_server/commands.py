"""mien_server's subcommands for the ``mien`` CLI: ``mien serve [--host] [--port] [--data]``
(uvicorn; REST, websockets and the web client). ``uvicorn_config`` is the one place the
server's uvicorn options are chosen, so tests run exactly what ``mien serve`` runs."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

import uvicorn
from uvicorn.config import WS_PROTOCOLS

from mien_server.app import create_app
from mien_server.settings import Settings


def ws_protocol() -> str:
    # The sans-I/O implementation is leaner per connection; older uvicorns lack it.
    return "websockets-sansio" if "websockets-sansio" in WS_PROTOCOLS else "websockets"


def uvicorn_config(settings: Settings, *, log_level: str = "info", **extra: Any) -> uvicorn.Config:
    """uvicorn options for ``create_app(settings)``: permessage-deflate off (it doubles CPU
    and saves nothing on small binary frames), frame cap and pings from the settings."""
    return uvicorn.Config(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        ws=ws_protocol(),  # type: ignore[arg-type]
        ws_per_message_deflate=False,
        ws_max_size=settings.max_frame_bytes,
        ws_ping_interval=settings.ping_interval_s,
        ws_ping_timeout=settings.ping_timeout_s,
        timeout_graceful_shutdown=5,
        log_level=log_level,
        **extra,
    )


def settings_from_args(args: argparse.Namespace) -> Settings:
    """``MIEN_*`` environment, overridden by the options given on the command line."""
    overrides: dict[str, Any] = {}
    if args.host is not None:
        overrides["host"] = args.host
    if args.port is not None:
        overrides["port"] = args.port
    if args.data is not None:
        overrides["data_dir"] = args.data
    return Settings(**overrides)


def serve(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s:     %(name)s: %(message)s")
    logging.getLogger("alembic.runtime.plugins").setLevel(logging.WARNING)
    uvicorn.Server(uvicorn_config(settings)).run()
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "serve",
        help="serve REST, websockets and the web client",
        description="Serve mien: REST API, websockets and the web client at /. Every "
        "setting can also come from MIEN_* environment variables.",
    )
    p.add_argument("--host", default=None, help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default 8000)")
    p.add_argument(
        "--data", type=Path, default=None, help="data folder: database and secret (default ./var)"
    )
    p.set_defaults(func=serve)
