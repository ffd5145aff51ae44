"""The browser tests' shared fixtures: one mien server (a real process) and one headless
Chromium per test module. A module that needs another server (a different tick rate)
defines its own ``server``."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from browser_helpers import launch_browser, playwright_or_skip, running_server


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    with running_server(tmp_path_factory.mktemp("server")) as srv:
        yield srv


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    sync_playwright = playwright_or_skip()
    with sync_playwright() as p:
        br = launch_browser(p)
        yield br
        br.close()
