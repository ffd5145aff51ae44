"""Fixtures for the deployment tests: a private room book and asset cache
(session_state.private_state), and one fitted face (fitted once per session; the store
holds it under as many avatar ids as needed)."""

from __future__ import annotations

from typing import Any

import pytest
from session_state import private_state  # noqa: F401 - autouse here (session_state)


@pytest.fixture(scope="session")
def fitted() -> Any:
    from mien_client.bot import synthetic_photo
    from mien_face.fit import fit_photo
    from mien_server.routers import images

    png, pupils, closed = synthetic_photo(0)
    bundle = fit_photo(png, pupils, eyes_closed=closed, name="deploy")
    return images.fitted(bundle)
