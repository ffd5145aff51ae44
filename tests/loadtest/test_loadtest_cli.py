"""``mien loadtest`` itself: a short real run against a spawned server writes a result
with every field and sane values (per-receiver frames and gaps, the server's and the
bots' CPU apart); other hosts and unbounded runs are refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from mien_loadtest.errors import LoadTestError
from mien_loadtest.report import FIELDS
from mien_loadtest.runner import Options, check

MIEN = [sys.executable, "-m", "mien_cli", "loadtest"]


def test_a_short_spawned_run_reports_every_field(tmp_path: Path) -> None:
    out = tmp_path / "result.json"
    png = tmp_path / "result.png"
    t0 = time.monotonic()
    args = ["--spawn", "--rooms", "2", "--avatars", "5", "--script", "continuous"]
    args += ["--duration", "3", "--out", str(out), "--plot", str(png), "--quiet"]
    args += ["--bots-nice", "5"]
    proc = subprocess.run([*MIEN, *args], capture_output=True, text=True, timeout=90)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert time.monotonic() - t0 < 60  # bounded: 3 s of scripts plus setup
    doc = json.loads(out.read_text())
    for name in FIELDS:
        assert name in doc, name
    assert png.stat().st_size > 1000
    assert doc["receivers"] == 10 and doc["errors"] == {}
    # 5 avatars changing every 30 Hz tick, seen by the 5 members of each room: most of it
    # delivered, never more (a 1.7 s window under -n 3 on 2 cores: a clean-clone run of
    # 68e10a3 saw 73 %; what mien delivers is measured by the benchmarks, not here)
    assert 0.6 * 30 * 5 * 5 * 2 <= doc["delivered_updates_per_s"] <= 1.05 * 30 * 5 * 5 * 2
    # eyes + gaze + head: 7-8 bytes an entry, 30 a second, plus shared frame overhead
    assert 200 <= doc["ws_bytes_per_avatar_per_receiver"] <= 500
    assert doc["tcp_bytes_per_avatar_per_receiver"] > doc["ws_bytes_per_avatar_per_receiver"]
    # ~20 bytes a tick; the 1.7 s window holds 51 +- 1 of an avatar's ticks (603 seen)
    assert 0 < doc["uplink_ws_bytes_per_avatar"] < 650
    lat = doc["latency_ms"]
    assert lat["samples"] > 50 and 0 < lat["p50"] <= lat["p99"] < 1000
    assert doc["server_cpu_us_per_delivered"] > 0
    assert doc["server_rss_mib"]["peak"] > 10
    assert doc["arrival_age"]["updates_max"] is not None
    # per receiver: every one of the 10 read frames all along (5 avatars: up to 90 a
    # second), and no gap came near the window's length
    f = doc["receivers_frames"]
    assert f["receivers"] == 10
    assert 20 <= f["frames_per_s"]["min"] <= f["frames_per_s"]["p50"] <= 95
    assert 0 < f["max_gap_ms"]["p50"] <= f["max_gap_ms"]["max"] < 1000
    assert f["max_gap_ticks"]["max"] == pytest.approx(f["max_gap_ms"]["max"] * 30 / 1e3)
    # the server's CPU and the bots' apart, each in cores
    assert 0 < doc["server_cpu_cores"] < 2 and 0 < doc["bots_cpu_cores"] < 4
    assert doc["bot_processes"] >= 1
    # --bots-nice: every bot ran 5 nicer than this test (the server did not)
    assert doc["bots_nice"] == [os.getpriority(os.PRIO_PROCESS, 0) + 5]
    assert "frames/s per receiver" in proc.stdout and "CPU: server" in proc.stdout


def test_sigterm_stops_the_server_and_bots_it_started(tmp_path: Path) -> None:
    args = ["--spawn", "--avatars", "4", "--script", "continuous", "--duration", "60"]
    proc = subprocess.Popen(
        [*MIEN, *args, "--out", str(tmp_path / "r.json"), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        me = psutil.Process(proc.pid)
        deadline = time.monotonic() + 60
        kids: list[psutil.Process] = []
        while time.monotonic() < deadline:  # until the server and the bots are running
            kids = me.children(recursive=True)
            if any("mien_loadtest.bots" in " ".join(k.cmdline()) for k in kids):
                break
            time.sleep(0.2)
        assert any("serve" in k.cmdline() for k in kids), [k.cmdline() for k in kids]
        proc.terminate()
        assert proc.wait(30) == 128 + 15
        _, alive = psutil.wait_procs(kids, timeout=15)
        assert alive == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize(
    "url", ["http://10.0.0.1:8000", "http://example.com", "ws://192.168.1.2/ws"]
)
def test_other_hosts_are_refused(url: str) -> None:
    with pytest.raises(LoadTestError, match=r"only loads servers on this machine"):
        check(Options(server=url))
    proc = subprocess.run(
        [*MIEN, "--server", url, "--out", "/dev/null"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and "127.0.0.1" in proc.stderr


@pytest.mark.parametrize(
    ("opts", "fragment"),
    [
        (Options(spawn=True, avatars=5000), "--avatars"),
        (Options(spawn=True, rooms=100), "--rooms"),
        (Options(spawn=True, duration=3600), "--duration"),
        (Options(spawn=True, avatars=1000, clients=1000, rooms=8), "--clients"),
        (Options(), "exactly one of"),
        (Options(spawn=True, target="naive"), "--spawn starts mien"),
        (Options(spawn=True, bots_nice=20), "--bots-nice"),
        (Options(spawn=True, bots_nice=-1), "--bots-nice"),
    ],
)
def test_unbounded_or_contradictory_runs_are_refused(opts: Options, fragment: str) -> None:
    with pytest.raises(LoadTestError, match=fragment):
        check(opts)
