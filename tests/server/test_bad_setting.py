"""`mien serve`, `mien migrate` and `mien demo` with a MIEN_* setting out of range or of
the wrong type: one line on stderr naming the variable, its value and what is wrong,
exit 2, no traceback, nothing printed on stdout and nothing written to the data folder."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.parametrize(
    ("command", "variable", "value", "says"),
    [
        ("serve", "MIEN_CLUSTER_FRAME_HZ", "0", "greater than 0"),
        ("serve", "MIEN_PORT", "eighty", "valid integer"),
        ("migrate", "MIEN_TICK_HZ", "-30", "greater than 0"),
        ("demo", "MIEN_FRAME_DELAY_S", "-1", "greater than or equal to 0"),
    ],
)
def test_a_bad_setting_is_named_in_one_line(
    command: str, variable: str, value: str, says: str, tmp_path: Path
) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MIEN_")}
    env[variable] = value
    r = subprocess.run(
        [sys.executable, "-m", "mien_cli", command, "--data", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert r.returncode == 2, r.stderr
    assert r.stdout == ""
    assert r.stderr.strip().count("\n") == 0, r.stderr
    assert f"mien {command}: bad setting: {variable}={value}: " in r.stderr
    assert says in r.stderr
    assert "Traceback" not in r.stderr
    assert not any(tmp_path.iterdir()), "nothing written"
