"""How `make test` spreads the suite over pytest-xdist workers (`-n 3 --dist loadgroup`):
the browser tests in two groups of about equal time (BROWSER_A and the rest), so at most
two workers drive Chromium at once and neither group is the long pole (in one group the
browser files took 436 of a run's 469 s), and every other file in a group of its own, so
its module fixtures (servers, clusters, seeded stores) are made once. What a browser test
times against a bound runs in the timing phase, alone (below). Most of the suite waits on
real processes and sockets, not on the CPU, which is why three workers on two cores
finish in about half the time of one.

The files in TIMING measure time or rates against a bound (p99 under a flood, frames a
second, a report every 2 s, a drain's deadline): they are marked ``timing`` and `make
test` runs them after the parallel part, alone, so two other workers cannot move them. A
single test elsewhere that does the same carries ``@pytest.mark.timing`` itself (the
browser room's click-to-draw bound, the pinned load test's delivered rates)."""

from __future__ import annotations

from pathlib import Path

import pytest

E2E = Path(__file__).parent / "e2e"
# about half the browser files' time (a run of 2026-12-15: 223 of 470 s)
BROWSER_A = frozenset({"test_browser_drive", "test_browser_studio_source", "test_browser_errors"})
TIMING = frozenset(
    {
        "test_ws_load",
        "test_ws_latency",
        "test_ws_frame_pace",
        "test_ws_probes",
        "test_drain",
        "test_browser_latency",
    }
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = Path(str(item.path))
        if E2E in path.parents:
            group = "browser-a" if path.stem in BROWSER_A else "browser-b"
        else:
            group = path.stem
        item.add_marker(pytest.mark.xdist_group(group))
        if path.stem in TIMING:
            item.add_marker(pytest.mark.timing)
