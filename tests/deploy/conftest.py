"""Fixtures for the deployment tests: a private room book and asset cache, and one fitted
face (fitted once per session; the store holds it under as many avatar ids as needed)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest


@pytest.fixture(scope="session", autouse=True)
def private_state(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    base = tmp_path_factory.mktemp("deploy-state")
    old = {k: os.environ.get(k) for k in ("MIEN_ROOMS", "MIEN_CACHE")}
    os.environ["MIEN_ROOMS"] = str(base / "rooms.json")
    os.environ["MIEN_CACHE"] = str(base / "cache")
    yield base
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def fitted() -> Any:
    from mien_client.bot import synthetic_photo
    from mien_face.fit import fit_photo
    from mien_server.routers import images

    png, pupils, closed = synthetic_photo(0)
    bundle = fit_photo(png, pupils, eyes_closed=closed, name="deploy")
    return images.fitted(bundle)
