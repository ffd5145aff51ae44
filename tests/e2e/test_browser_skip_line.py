"""What a plain ``make test`` says when Chromium is missing: the browser tests skip, and the
run ends with one line saying how many and where Chromium comes from; under CI=true the
same tests fail instead. Checked in a child pytest that loads this folder's conftest (its
``browser`` fixture and summary hook) as a plugin, runs two tests that need the browser,
with MIEN_CHROMIUM naming a binary that does not exist."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
NOWHERE = "/nonexistent/mien-test/chromium"
TWO_BROWSER_TESTS = """
def test_one(browser):
    assert browser is not None


def test_two(browser):
    assert browser is not None
"""


def run(tmp: Path, ci: bool) -> subprocess.CompletedProcess[str]:
    (tmp / "test_needs_browser.py").write_text(TWO_BROWSER_TESTS)
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    # this folder (its conftest and browser_helpers) and tests/ (serve_process, which
    # browser_helpers imports; pytest puts it on the path only under this repo's config)
    env.update(MIEN_CHROMIUM=NOWHERE, PYTHONPATH=os.pathsep.join([str(HERE), str(HERE.parent)]))
    if ci:
        env["CI"] = "true"
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "conftest"],
        cwd=tmp,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_a_run_without_chromium_ends_with_one_line_saying_so(tmp_path: Path) -> None:
    plain = run(tmp_path, ci=False)
    assert plain.returncode == 0, plain.stdout[-3000:]
    line = (
        f"2 browser tests skipped: Chromium not found at {NOWHERE} "
        "(Debian package `chromium`; `apt-get install chromium`)"
    )
    assert plain.stdout.count(line) == 1, plain.stdout[-3000:]
    assert "2 skipped" in plain.stdout

    ci = run(tmp_path, ci=True)
    assert ci.returncode != 0, ci.stdout[-3000:]
    assert f"CI=true but {NOWHERE} is missing" in ci.stdout, ci.stdout[-3000:]
    assert "browser tests skipped" not in ci.stdout
