"""The browser tests' shared fixtures: one mien server (a real process) and one headless
Chromium per test module. A module that needs another server (a different tick rate)
defines its own ``server``."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from browser_helpers import (
    CHROMIUM,
    CHROMIUM_MISSING,
    launch_browser,
    playwright_or_skip,
    running_server,
)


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


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: Any) -> None:
    """One line at the end of a run that skipped browser tests, saying how many and why
    (outside CI they skip when Chromium is missing; under CI=true they fail instead)."""
    missing = playwright = 0
    for report in terminalreporter.stats.get("skipped", []):
        longrepr = report.longrepr
        reason = str(longrepr[2] if isinstance(longrepr, tuple) else longrepr)
        if CHROMIUM_MISSING in reason:
            missing += 1
        elif "'playwright' is not installed" in reason:
            playwright += 1
    if missing:
        terminalreporter.write_line(
            f"{missing} browser test{'s' if missing != 1 else ''} skipped: Chromium not found "
            f"at {CHROMIUM} (Debian package `chromium`; `apt-get install chromium`)",
            yellow=True,
            bold=True,
        )
    if playwright:
        terminalreporter.write_line(
            f"{playwright} browser test{'s' if playwright != 1 else ''} skipped: the Python "
            "package playwright is not installed (`.venv/bin/pip install -e '.[dev]'`)",
            yellow=True,
            bold=True,
        )
