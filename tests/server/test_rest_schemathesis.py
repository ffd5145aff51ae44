"""schemathesis against a running ``mien serve`` and its /openapi.json (through
bench/schemathesis_run.py, bounded to a few seconds): no 5xx, no response that breaks the
published schema, no undeclared status, header or content type."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "schemathesis_run.py"


@pytest.mark.slow
def test_schemathesis_finds_no_failures() -> None:
    if shutil.which("st", path=str(Path(sys.executable).parent)) is None:
        if os.environ.get("CI") == "true":
            pytest.fail("schemathesis is not installed (pip install schemathesis)")
        pytest.skip("schemathesis is not installed (pip install schemathesis)")
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--max-examples", "10"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0, out.stdout[-6000:] + out.stderr[-2000:]
    assert " passed" in out.stdout
