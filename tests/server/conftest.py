"""Fixtures for server tests: a real uvicorn on an ephemeral port, run with the very
options ``mien serve`` uses (``uvicorn_config``), either in a thread of this process
(``server_factory`` / ``live_server``) or as a separate ``mien serve`` process
(``spawn_server``, for kill -9 and restart tests). Plus the sample portraits and a fitted
bundle, made once per session."""

from __future__ import annotations

import io
import sqlite3
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from PIL import Image

from mien_server.embedded import EmbeddedServer
from mien_server.settings import Settings

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "face"))
from portraits import (  # noqa: E402
    ASTRONAUT,
    ASTRONAUT_NOSE,
    ASTRONAUT_PUPILS,
    HOPPER,
    HOPPER_NOSE,
    HOPPER_PUPILS,
)
from serve_process import ServeProcess  # noqa: E402


def db_counts(db: Path) -> dict[str, int]:
    """Rows per table, read straight from the SQLite file (not through the server)."""
    con = sqlite3.connect(db)
    try:
        return {
            t: con.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
            for t in ("avatars", "blobs", "avatar_files", "rooms", "expressions")
        }
    finally:
        con.close()


class LiveServer(EmbeddedServer):
    """The server under test (an EmbeddedServer), with views the tests use."""

    @property
    def ws_url(self) -> str:
        return f"ws://{self.settings.host}:{self.settings.port}"

    @property
    def db(self) -> Path:
        return self.settings.sqlite_path()

    @property
    def app(self) -> Any:
        assert self.server is not None
        return self.server.config.app

    def counts(self) -> dict[str, int]:
        return db_counts(self.db)

    def client(self, **kw: Any) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30.0, **kw)


@pytest.fixture
def server_factory(tmp_path: Path) -> Iterator[Callable[..., LiveServer]]:
    """``start(data_dir=None, **settings)`` -> a started LiveServer; all stopped after."""
    started: list[LiveServer] = []

    def start(data_dir: Path | None = None, **overrides: Any) -> LiveServer:
        settings = Settings(
            host="127.0.0.1",
            port=0,
            data_dir=data_dir or tmp_path / f"data{len(started)}",
            **overrides,
        )
        srv = LiveServer(settings).start()
        started.append(srv)
        return srv

    yield start
    for srv in started:
        srv.stop()


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """One server per test module, default settings, its own data folder."""
    data = tmp_path_factory.mktemp("live")
    srv = LiveServer(Settings(host="127.0.0.1", port=0, data_dir=data)).start()
    yield srv
    srv.stop()


@pytest.fixture
def client(live_server: LiveServer) -> Iterator[httpx.Client]:
    with live_server.client() as c:
        yield c


@pytest.fixture
def spawn_server(tmp_path: Path) -> Iterator[Callable[..., ServeProcess]]:
    """``spawn(data_dir, **settings)`` -> a ready ``mien serve`` child (serve_process;
    ``secret="x"`` is MIEN_SECRET=x); all ended after (SIGTERM, then SIGKILL)."""
    children: list[ServeProcess] = []

    def spawn(data_dir: Path, **settings: str) -> ServeProcess:
        log = tmp_path / f"serve{len(children)}.log"
        child = ServeProcess.spawn(data_dir, log, settings=settings)
        children.append(child)
        child.wait_ready(60.0)
        return child

    yield spawn
    for child in children:
        child.stop()


# -- sample images -----------------------------------------------------------------


@dataclass(frozen=True)
class Portrait:
    data: bytes
    pupils: tuple[float, float, float, float]
    nose: tuple[float, float]
    size: tuple[int, int]
    media_type: str

    @property
    def pupils_text(self) -> str:
        return ",".join(f"{v:g}" for v in self.pupils)

    @property
    def nose_text(self) -> str:
        return ",".join(f"{v:g}" for v in self.nose)


def _portrait(path: Path, pupils: Any, nose: Any, media_type: str) -> Portrait:
    data = path.read_bytes()
    with Image.open(io.BytesIO(data)) as im:
        size = im.size
    return Portrait(data, pupils, nose, size, media_type)


@pytest.fixture(scope="session")
def astronaut() -> Portrait:
    return _portrait(ASTRONAUT, ASTRONAUT_PUPILS, ASTRONAUT_NOSE, "image/png")


@pytest.fixture(scope="session")
def hopper() -> Portrait:
    return _portrait(HOPPER, HOPPER_PUPILS, HOPPER_NOSE, "image/jpeg")


@pytest.fixture(scope="session")
def astronaut_bundle(astronaut: Portrait) -> dict[str, bytes]:
    """The files ``mien fit`` writes for the astronaut."""
    from mien_face.bundle import make_bundle
    from mien_face.images import load_image

    return make_bundle(
        load_image(astronaut.data), astronaut.pupils, nose=astronaut.nose, name="astronaut"
    ).files()
