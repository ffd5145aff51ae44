"""``private_state``: a session's own room book and asset cache (MIEN_ROOMS and
MIEN_CACHE in a temporary folder, never the user's), the old values put back after.
A folder's conftest that imports it makes it autouse there (tests/client, tests/deploy)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture(scope="session", autouse=True)
def private_state(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """MIEN_ROOMS and MIEN_CACHE point into a temporary folder for the whole session."""
    base = tmp_path_factory.mktemp("private-state")
    old = {k: os.environ.get(k) for k in ("MIEN_ROOMS", "MIEN_CACHE")}
    os.environ["MIEN_ROOMS"] = str(base / "rooms.json")
    os.environ["MIEN_CACHE"] = str(base / "cache")
    yield base
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
