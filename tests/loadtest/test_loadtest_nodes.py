"""``mien loadtest --server URL1,URL2``: two real ``mien serve`` processes, one room on
each (``--spread rooms``); ``--spawn --nodes 2``: two nodes sharing one room through a
Redis (issue 13's cluster), members alternating; the report shows each node's receivers,
deliveries, CPU and frames. ``--pin`` puts the servers on the first CPU and the bots on
the others, and gives the servers back their CPUs afterwards."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import secrets
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from redis_process import redis_binary
from serve_process import ServeProcess

from mien_loadtest.errors import LoadTestError
from mien_loadtest.runner import Options, check, cpu_list

MIEN = [sys.executable, "-m", "mien_cli"]


@contextlib.contextmanager
def mien_serve(data: Path, *extra: str) -> Iterator[tuple[str, int]]:
    """A plain ``mien serve`` on a free port (serve_process); yields (URL, pid)."""
    data.mkdir()
    settings = {"secret": secrets.token_urlsafe(32), "rate_per_s": "90", "rate_burst": "120"}
    child = ServeProcess.spawn(data, data / "server.log", args=extra, settings=settings)
    try:
        child.wait_ready(90.0)  # imports take long on a busy machine
        yield child.url, child.pid
    finally:
        child.stop(grace=10.0)


@pytest.mark.timing  # delivered rates with the bots on one CPU: run alone (tests/conftest.py)
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="--pin needs two CPUs")
def test_two_servers_one_room_each_pinned(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    every = sorted(os.sched_getaffinity(0))
    with mien_serve(tmp_path / "a") as (url_a, pid_a), mien_serve(tmp_path / "b") as (url_b, pid_b):
        args = ["loadtest", "--server", f"{url_a},{url_b}", "--rooms", "2", "--avatars", "3"]
        args += ["--script", "continuous", "--duration", "3", "--pin", "--out", str(out)]
        proc = subprocess.run(
            [*MIEN, *args, "--quiet"], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        # the servers have their CPUs back
        assert sorted(os.sched_getaffinity(pid_a)) == every
        assert sorted(os.sched_getaffinity(pid_b)) == every
    doc = json.loads(out.read_text())
    assert doc["errors"] == {} and doc["receivers"] == 6
    nodes = doc["nodes"]
    assert [n["url"] for n in nodes] == [url_a, url_b]
    assert [n["pid"] for n in nodes] == [pid_a, pid_b]
    for n in nodes:
        # one room of 3 avatars changing every tick, seen by its 3 members, on each node
        assert n["receivers"] == 3
        assert 0.8 * 270 <= n["delivered_updates_per_s"] <= 1.05 * 270
        assert n["server_cpu_cores"] > 0
        assert n["frames_per_s"]["min"] >= 20  # no receiver starved
        assert 0 < n["max_gap_ms"]["max"] < 1000
    assert doc["delivered_updates_per_s"] == pytest.approx(
        sum(n["delivered_updates_per_s"] for n in nodes)
    )
    assert doc["cpus"] == {"server": every[:1], "bots": every[1:]}
    assert "node 1 " + url_b in proc.stdout and "CPU: server" in proc.stdout


def test_spawned_nodes_share_one_room_through_redis(tmp_path: Path) -> None:
    """--spawn --nodes 2: two mien serve on one store and a Redis of the run's own; the
    room's members alternate between them and every member sees every avatar."""
    redis_binary()  # a skip without it (a failure under CI=true)
    out = tmp_path / "r.json"
    args = ["loadtest", "--spawn", "--nodes", "2", "--avatars", "4", "--script", "continuous"]
    args += ["--duration", "3", "--out", str(out), "--quiet"]
    proc = subprocess.run([*MIEN, *args], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert doc["errors"] == {} and doc["receivers"] == 4
    nodes = doc["nodes"]
    assert len(nodes) == 2 and len({n["pid"] for n in nodes}) == 2
    demand = 30 * 4 * 4  # 4 avatars every tick, each seen by the 4 members
    for n in nodes:
        assert n["receivers"] == 2
        # each node's two members get the other node's avatars too (half the room)
        assert n["delivered_updates_per_s"] > 0.25 * demand
        assert n["frames_per_s"]["min"] >= 10 and n["server_cpu_cores"] > 0
    assert doc["delivered_updates_per_s"] > 0.6 * demand
    assert "node 1 " in proc.stdout


def _maps(pid: int) -> str:
    return Path(f"/proc/{pid}/maps").read_text()


@pytest.mark.skipif(importlib.util.find_spec("uvloop") is None, reason="uvloop is optional")
def test_mien_serve_loop_uvloop_runs_on_uvloop_and_asyncio_stays_the_default(
    tmp_path: Path,
) -> None:
    with mien_serve(tmp_path / "u", "--loop", "uvloop") as (url, pid):
        assert httpx.get(url + "/healthz", timeout=10).status_code == 200
        assert "/uvloop/loop" in _maps(pid)  # its extension module is loaded
    with mien_serve(tmp_path / "a") as (url, pid):
        assert httpx.get(url + "/healthz", timeout=10).status_code == 200
        assert "/uvloop/loop" not in _maps(pid)


def test_bad_server_lists_and_cpu_sets_are_refused() -> None:
    url = "http://127.0.0.1:8000"
    with pytest.raises(LoadTestError, match="--rooms 2 or more"):
        check(Options(server=f"{url},http://127.0.0.1:8001"))
    with pytest.raises(LoadTestError, match="given twice"):
        check(Options(server=f"{url},{url}", rooms=2))
    with pytest.raises(LoadTestError, match="only loads servers on this machine"):
        check(Options(server=f"{url},http://10.1.2.3:8000", rooms=2))
    with pytest.raises(LoadTestError, match="SERVER_CPUS:BOT_CPUS"):
        check(Options(spawn=True, taskset="0"))
    with pytest.raises(LoadTestError, match="not a CPU list"):
        check(Options(spawn=True, taskset="a:1"))
    with pytest.raises(LoadTestError, match="is not one this process may use"):
        check(Options(spawn=True, taskset="0:4096"))
    with pytest.raises(LoadTestError, match="--nodes is for --spawn"):
        check(Options(server=url, nodes=2))
    with pytest.raises(LoadTestError, match="--spread members|needs redis-server"):
        check(Options(spawn=True, nodes=2, spread="rooms"))
    assert cpu_list("0,2-3") == [0, 2, 3]
    proc = subprocess.run(
        [*MIEN, "loadtest", "--spawn", "--taskset", "x", "--out", "/dev/null"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "--taskset" in proc.stderr
