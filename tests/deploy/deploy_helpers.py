"""Real deployments for the deploy tests: ``mien serve`` child processes
(serve_process.ServeProcess) sharing one data folder (one SQLite store, one secret),
haproxy started with docker/haproxy.cfg on free ports, and a store seeded with a room and
fitted avatars before the nodes start."""

from __future__ import annotations

import contextlib
import csv
import io
import os
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
from serve_process import ServeProcess, end, free_port, need_program, without_mien

from mien_client.access import RoomAccess
from mien_client.rest import Credentials

ROOT = Path(__file__).resolve().parents[2]
HAPROXY_CFG = ROOT / "docker" / "haproxy.cfg"
SECRET = "deploy-test-secret-" + "x" * 24


def haproxy_binary() -> str:
    """haproxy's path; a skip without it, a failure under CI=true (.ci/run installs it)."""
    return need_program("haproxy", "apt-get install haproxy", "/usr/sbin/haproxy")


def node_env() -> dict[str, str]:
    """This environment without its MIEN_* variables, plus the deployment's secret and the
    session's private room book (session_state.private_state)."""
    env = without_mien()
    env.update({"MIEN_SECRET": SECRET, "MIEN_ROOMS": os.environ.get("MIEN_ROOMS", "")})
    return env


def start_node(name: str, data_dir: Path, logs: Path, **settings: str) -> ServeProcess:
    """A ``mien serve`` child (not waited for): ready means /readyz 200, and ``stop()``
    is SIGINT, which stops at once (SIGTERM, ``sigterm()``, is the drain under test)."""
    return ServeProcess.spawn(
        data_dir,
        logs / f"{name}.log",
        name=name,
        env=node_env(),
        settings=settings,
        ready_path="/readyz",
        stop_signal=signal.SIGINT,
    )


@dataclass
class Haproxy:
    port: int
    stats_port: int
    proc: subprocess.Popen[bytes]
    log: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def servers(self) -> dict[str, dict[str, str]]:
        """backend ``mien``'s servers -> their stats row (status, scur, stot, ...)."""
        r = httpx.get(f"http://127.0.0.1:{self.stats_port}/stats;csv", timeout=2.0)
        r.raise_for_status()
        rows = csv.DictReader(io.StringIO(r.text.lstrip("# ")))
        return {
            row["svname"]: row
            for row in rows
            if row["pxname"] == "mien" and row["svname"] not in ("BACKEND", "FRONTEND")
        }

    def wait_status(self, status: dict[str, str], timeout: float = 10.0) -> float:
        """Until each named server has that status (UP, DOWN, ...) -> seconds waited."""
        start = time.monotonic()
        seen: dict[str, str] = {}
        while time.monotonic() - start < timeout:
            assert self.proc.poll() is None, self.log.read_text()
            seen = {k: v["status"] for k, v in self.servers().items()}
            if all(seen.get(k, "").startswith(v) for k, v in status.items()):
                return time.monotonic() - start
            time.sleep(0.05)
        raise AssertionError(f"haproxy servers {seen}, wanted {status}")

    def stop(self) -> None:
        end(self.proc, grace=10.0)


def start_haproxy(nodes: Sequence[ServeProcess], logs: Path) -> Haproxy:
    binary = haproxy_binary()
    port, stats = free_port(), free_port()
    env = {
        "PATH": os.environ.get("PATH", ""),
        "MIEN_LB_BIND": f"127.0.0.1:{port}",
        "MIEN_LB_STATS": f"127.0.0.1:{stats}",
    }
    for i, node in enumerate(nodes, 1):
        env[f"MIEN_NODE{i}"] = f"127.0.0.1:{node.port}"
    log = logs / "haproxy.log"
    proc = subprocess.Popen(
        [binary, "-db", "-f", str(HAPROXY_CFG)],
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
        env=env,
    )
    lb = Haproxy(port, stats, proc, log)
    deadline = time.monotonic() + 10
    while True:
        assert proc.poll() is None, log.read_text()
        with contextlib.suppress(httpx.HTTPError):
            lb.servers()
            return lb
        assert time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)


@dataclass(frozen=True)
class Seeded:
    access: RoomAccess
    avatars: tuple[Credentials, ...]


async def seed(data_dir: Path, fitted: Any, avatars: int) -> Seeded:
    """A room and ``avatars`` avatars (the same fitted face) in the SQLite store of
    ``data_dir``, written before any node starts; the nodes migrate nothing further."""
    from mien_server.settings import Settings
    from mien_server.store import Store

    store = Store(Settings(data_dir=data_dir, secret=SECRET).db_url())
    await store.open()
    try:
        room, key = await store.create_room("deploy", 255)
        creds = []
        for i in range(avatars):
            rec, owner = await store.create_avatar(
                f"member{i}",
                fitted.files,
                uvset=fitted.uvset,
                meta=fitted.meta,
                texture_size=fitted.texture_size,
            )
            creds.append(Credentials(rec.id, owner))
    finally:
        await store.close()
    return Seeded(RoomAccess(room.id, key), tuple(creds))


def ws_connections(node: ServeProcess) -> int:
    """The node's open websockets (its /metrics gauge)."""
    text = httpx.get(node.url + "/metrics", timeout=2.0).text
    for line in text.splitlines():
        if line.startswith("mien_ws_connections "):
            return int(float(line.split()[1]))
    raise AssertionError("no mien_ws_connections in /metrics")
