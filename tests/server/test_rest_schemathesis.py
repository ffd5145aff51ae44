"""schemathesis against a running ``mien serve`` and its /openapi.json (through
bench/schemathesis_run.py, bounded to about a minute): ``--checks all``, no check
excluded, against a default server (no API key) and one with MIEN_API_KEY; the stateful
phase follows the document's links from a created room or avatar to the routes its room
key or owner token opens. No 5xx, no response that breaks the published schema, no
schema-valid request refused (beyond bench/schemathesis.toml's 422s for face photos),
no credential ignored, no created resource missing. No reruns: each run must pass."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "schemathesis_run.py"


def run(*args: str, stateful: bool) -> str:
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--max-examples", "5", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stdout[-8000:] + out.stderr[-2000:]
    summary = out.stdout.split("SUMMARY")[-1]
    assert re.search(r"\b\d+ passed\b", summary) and "failure" not in summary, summary[-4000:]
    if stateful:  # the stateful phase ran and followed the document's links
        covered = re.search(r"API Links:\s+(\d+) covered", out.stdout)
        assert covered is not None and int(covered.group(1)) >= 1, out.stdout[-4000:]
    return out.stdout


def need_schemathesis() -> None:
    if shutil.which("st", path=str(Path(sys.executable).parent)) is None:
        if os.environ.get("CI") == "true":
            pytest.fail("schemathesis is not installed (pip install schemathesis)")
        pytest.skip("schemathesis is not installed (pip install schemathesis)")


# Each run gets its own time: with one budget for every phase, fuzzing spends it and the
# stateful phase may get none.
@pytest.mark.slow
def test_default_server_examples_coverage_fuzzing() -> None:
    need_schemathesis()
    out = run(
        "--mode",
        "default",
        "--phases",
        "examples,coverage,fuzzing",
        "--max-time",
        "12",
        stateful=False,
    )
    assert "default server (no API key)" in out


@pytest.mark.slow
@pytest.mark.parametrize(("mode", "seconds"), [("default", "8"), ("api-key", "12")])
def test_stateful_finds_no_failures(mode: str, seconds: str) -> None:
    """Stateful sequences from a created avatar or room: with MIEN_API_KEY they delete an
    avatar and then probe DELETE /api/avatars/{id} without and with a wrong token (401,
    not 404: ST401), and follow room creation to the join-token route with claims for
    avatars that do not exist (403, not 404: ST302) — issue 14's last two findings."""
    need_schemathesis()
    out = run("--mode", mode, "--phases", "stateful", "--max-time", seconds, stateful=True)
    assert ("MIEN_API_KEY set" if mode == "api-key" else "default server (no API key)") in out
