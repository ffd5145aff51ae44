"""Fixtures for the headless-client tests: a real server per module (uvicorn on
127.0.0.1, ephemeral port, its own data folder), a private room book and asset cache per
test session (never the user's), and one GL context."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import moderngl
import pytest
from client_helpers import ServerThread

from mien_face.render.context import create_context


@pytest.fixture(scope="session", autouse=True)
def private_state(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """MIEN_ROOMS and MIEN_CACHE point into a temporary folder for the whole session."""
    base = tmp_path_factory.mktemp("client-state")
    old = {k: os.environ.get(k) for k in ("MIEN_ROOMS", "MIEN_CACHE")}
    os.environ["MIEN_ROOMS"] = str(base / "rooms.json")
    os.environ["MIEN_CACHE"] = str(base / "cache")
    yield base
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerThread]:
    srv = ServerThread(tmp_path_factory.mktemp("server")).start()
    yield srv
    srv.stop()


@pytest.fixture(scope="session")
def gl() -> Iterator[moderngl.Context]:
    ctx = create_context()
    yield ctx
    ctx.release()
