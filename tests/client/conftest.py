"""Fixtures for the headless-client tests: a real server per module (uvicorn on
127.0.0.1, ephemeral port, its own data folder), a private room book and asset cache per
test session (never the user's: session_state.private_state), and one GL context."""

from __future__ import annotations

from collections.abc import Iterator

import moderngl
import pytest
from client_helpers import ServerThread
from session_state import private_state  # noqa: F401 - autouse here (session_state)

from mien_face.render.context import create_context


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
