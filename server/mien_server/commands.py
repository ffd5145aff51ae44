"""mien_server's subcommands for the ``mien`` CLI: ``mien serve [--host] [--port] [--data]``
(uvicorn; REST, websockets and the web client). ``uvicorn_config`` is the one place the
server's uvicorn options are chosen, so tests run exactly what ``mien serve`` runs.
``MienServer`` is uvicorn's server with the SIGTERM drain (drain.py): the first SIGTERM
drains and then exits 0 within ``drain_s``; a second signal (or SIGINT) stops at once."""

from __future__ import annotations

import argparse
import asyncio
import errno
import gc
import importlib.util
import logging
import signal
import socket
import sys
from pathlib import Path
from types import FrameType
from typing import Any

import uvicorn

from mien_server import http_guard, redact
from mien_server.app import create_app
from mien_server.drain import drain
from mien_server.settings import Settings
from mien_server.ws import uvicorn_options


def uvicorn_config(settings: Settings, *, log_level: str = "info", **extra: Any) -> uvicorn.Config:
    """uvicorn options for ``create_app(settings)``: the realtime side's websocket protocol
    (stalled peers aborted, TCP_USER_TIMEOUT, one framing per broadcast), permessage-deflate
    off (it doubles CPU and saves nothing on small binary frames), frame cap and pings;
    the HTTP guards (http_guard.py); and no token in any log line (redact.py)."""
    redact.install()
    app = create_app(settings)
    options = uvicorn_options(settings)
    http_guard.attach(app, options)  # the guards' counts on /metrics
    return uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        **options,
        timeout_graceful_shutdown=5,
        log_level=log_level,
        **extra,
    )


class MienServer(uvicorn.Server):
    """uvicorn's server, but the first SIGTERM drains (``drain.drain``) before the
    shutdown, and the process then exits 0 (uvicorn would re-raise the signal after its
    shutdown, so the exit status read "killed by SIGTERM" even after a clean stop). A
    second SIGTERM, or SIGINT, is uvicorn's own handling: stop now."""

    def __init__(self, config: uvicorn.Config) -> None:
        super().__init__(config)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._drain: asyncio.Task[int] | None = None
        self.draining = False

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        self._loop = asyncio.get_running_loop()
        await super().startup(sockets)

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        if sig == signal.SIGTERM and not self.draining and not self.should_exit:
            loop = self._loop
            if loop is not None and loop.is_running():
                self.draining = True
                loop.call_soon_threadsafe(self._start_drain)
                return
        super().handle_exit(sig, frame)

    def _start_drain(self) -> None:
        self._drain = asyncio.get_running_loop().create_task(self._drain_then_exit())

    async def _drain_then_exit(self) -> int:
        app: Any = self.config.app  # create_app's FastAPI (uvicorn_config)
        settings: Settings = app.state.services.settings
        loop = asyncio.get_running_loop()
        deadline = loop.time() + settings.drain_s
        closed = 0
        try:
            closed = await drain(app.state.realtime, settings, app.state.readiness)
        except Exception:
            logging.getLogger("mien.server").exception("the drain failed; stopping now")
        finally:
            # uvicorn's shutdown (listeners, leftover HTTP connections, lifespan) gets the
            # rest of the grace (whole seconds, at least one)
            self.config.timeout_graceful_shutdown = max(1, int(deadline - loop.time()))
            self.should_exit = True
        return closed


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


def tune_gc() -> None:
    """The serving process's collector, for steady frame timing. A full (generation 2)
    collection walks every tracked object — imports, the app, every connection — and at
    500 members took 60-150 ms, several times in 10 s (measured with gc.callbacks): each
    one a frame that much late for every member. So: freeze what exists at start (the
    imports and the app; never garbage), and keep full passes rare. The young passes are
    kept short rather than rare: at 1000 members a generation-0 pass over 50,000 objects
    took 13-18 ms on a loaded 2-core machine (a late frame for everyone every few
    seconds), over 10,000 objects 4-8 ms. Generation 1 runs every 100 of them, as often as
    before in allocations (10,000 x 100 against 50,000 x 20), and a full pass at most
    every 100 of those, a tenth as often as before (Python adds: only once the long-lived
    objects grew by a quarter). docs/PERFORMANCE.md, "A full-rate 1000-member room"."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(10_000, 100, 100)


def port_busy(host: str, port: int, command: str) -> str | None:
    """None when ``host:port`` can be listened on; else the one-line message that says
    so and how to choose another port (checked before anything is printed or seeded, so
    a busy port never ends in a traceback after the links)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        return f"mien {command}: cannot listen on {host!r}: {e.strerror}; choose another --host"
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
        try:
            s.bind(addr)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                return (
                    f"mien {command}: port {port} on {host} is busy (another server is "
                    f"listening there); choose another with --port, e.g. "
                    f"mien {command} --port {port + 1}  (make run PORT={port + 1})"
                )
            return f"mien {command}: cannot listen on {host}:{port}: {e.strerror}"
    return None


def serve(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    busy = port_busy(settings.host, settings.port, "serve")
    if busy:
        print(busy, file=sys.stderr)
        return 2
    tune_gc()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s:     %(name)s: %(message)s")
    logging.getLogger("alembic.runtime.plugins").setLevel(logging.WARNING)
    config = uvicorn_config(settings)
    if args.loop == "uvloop":  # measured: docs/PERFORMANCE.md
        if importlib.util.find_spec("uvloop") is None:
            print(
                "mien serve: --loop uvloop needs uvloop (pip install 'mien[uvloop]')",
                file=sys.stderr,
            )
            return 2
        config.loop = "uvloop"
    MienServer(config).run()
    return 0


def migrate(args: argparse.Namespace) -> int:
    """``mien migrate``: bring the store's schema to the newest revision, then exit (what
    ``mien serve`` does at every start; run it once before starting several nodes on one
    database, as docker/compose.yaml's ``migrate`` service does)."""
    from alembic.script import ScriptDirectory
    from sqlalchemy.engine import make_url

    from mien_server.store import Store
    from mien_server.store.migrate import alembic_config

    settings = Settings(**({"data_dir": args.data} if args.data is not None else {}))
    url = settings.db_url()
    try:
        shown = make_url(url).render_as_string(hide_password=True)
    except Exception:
        print("mien migrate: MIEN_DATABASE_URL is not a database URL", file=sys.stderr)
        return 2

    async def run() -> None:
        store = Store(url)
        try:
            await store.open()
        finally:
            await store.close()

    logging.basicConfig(level=logging.WARNING)
    try:
        asyncio.run(run())
    except Exception as e:  # unreachable database, bad credentials, a failed migration
        print(f"mien migrate: cannot migrate {shown}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    print(f"mien migrate: {shown} is at revision {head}")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "serve",
        help="serve REST, websockets and the web client",
        description="Serve mien: REST API, websockets and the web client at /. Every "
        "setting can also come from MIEN_* environment variables. SIGTERM drains: /readyz "
        "answers 503, members are closed with 1012, and the process exits 0 within "
        "MIEN_DRAIN_S (docs/DEPLOY.md); a second signal stops at once.",
    )
    p.add_argument("--host", default=None, help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default 8000)")
    p.add_argument(
        "--data", type=Path, default=None, help="data folder: database and secret (default ./var)"
    )
    p.add_argument(
        "--loop",
        choices=("asyncio", "uvloop"),
        default="asyncio",
        help="the event loop: asyncio (the default) or uvloop (if installed; measured in "
        "docs/PERFORMANCE.md)",
    )
    p.set_defaults(func=serve)
    m = subparsers.add_parser(
        "migrate",
        help="bring the database's schema to the newest revision and exit",
        description="Migrate the store (MIEN_DATABASE_URL, else SQLite in the data "
        "folder) to the newest schema revision and exit; mien serve does the same at start.",
    )
    m.add_argument("--data", type=Path, default=None, help="data folder for SQLite (default ./var)")
    m.set_defaults(func=migrate)
