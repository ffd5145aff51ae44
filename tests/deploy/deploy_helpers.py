"""Real deployments for the deploy tests: ``mien serve`` child processes sharing one
data folder (one SQLite store, one secret), haproxy started with docker/haproxy.cfg on
free ports, and a store seeded with a room and fitted avatars before the nodes start."""

from __future__ import annotations

import contextlib
import csv
import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from mien_client.access import RoomAccess
from mien_client.rest import Credentials

ROOT = Path(__file__).resolve().parents[2]
HAPROXY_CFG = ROOT / "docker" / "haproxy.cfg"
SECRET = "deploy-test-secret-" + "x" * 24


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def haproxy_binary() -> str:
    """haproxy's path; a skip without it, a failure under CI=true (.ci/run installs it)."""
    found = shutil.which("haproxy") or (
        "/usr/sbin/haproxy" if os.access("/usr/sbin/haproxy", os.X_OK) else None
    )
    if found is None:
        msg = "haproxy is not installed (apt-get install haproxy)"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    return found


def node_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MIEN_")}
    env.update({"MIEN_SECRET": SECRET, "MIEN_ROOMS": os.environ.get("MIEN_ROOMS", "")})
    env.update(extra)
    return env


@dataclass
class Node:
    """One ``mien serve`` child (the real command line)."""

    name: str
    port: int
    proc: subprocess.Popen[bytes]
    log: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def text(self) -> str:
        return self.log.read_text(errors="replace")[-4000:]

    def readyz(self) -> tuple[int, dict[str, Any]]:
        r = httpx.get(self.url + "/readyz", timeout=2.0)
        return r.status_code, r.json()

    def wait_ready(self, timeout: float = 150.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"{self.name} exited {self.proc.returncode}: {self.text()}")
            with contextlib.suppress(httpx.HTTPError):
                if self.readyz()[0] == 200:
                    return
            time.sleep(0.1)
        raise AssertionError(f"{self.name} never became ready: {self.text()}")

    def sigterm(self) -> float:
        """Send SIGTERM; returns the monotonic time it was sent."""
        os.kill(self.proc.pid, signal.SIGTERM)
        return time.monotonic()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def start_node(name: str, data_dir: Path, logs: Path, **env: str) -> Node:
    port = free_port()
    log = logs / f"{name}.log"
    proc = subprocess.Popen(
        [sys.executable, "-m", "mien_cli", "serve", "--port", str(port), "--data", str(data_dir)],
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
        env=node_env(**{f"MIEN_{k.upper()}": v for k, v in env.items()}),
    )
    return Node(name, port, proc, log)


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
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def start_haproxy(nodes: Sequence[Node], logs: Path) -> Haproxy:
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


def ws_connections(node: Node) -> int:
    """The node's open websockets (its /metrics gauge)."""
    text = httpx.get(node.url + "/metrics", timeout=2.0).text
    for line in text.splitlines():
        if line.startswith("mien_ws_connections "):
            return int(float(line.split()[1]))
    raise AssertionError("no mien_ws_connections in /metrics")


@dataclass
class Redis:
    port: int
    proc: subprocess.Popen[bytes]

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def start_redis(logs: Path) -> Redis:
    """A redis-server of the test's own on a free port, nothing kept on disk (never the
    shared one at 6379); a skip without the binary, a failure under CI=true."""
    binary = shutil.which("redis-server")
    if binary is None:
        msg = "redis-server is not installed (apt-get install redis-server)"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    port = free_port()
    log = logs / "redis.log"
    proc = subprocess.Popen(
        [binary, "--port", str(port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no"]
        + ["--dir", str(logs)],
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
    )
    deadline = time.monotonic() + 10
    while True:
        assert proc.poll() is None, log.read_text()
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.5) as s:
            s.sendall(b"PING\r\n")
            if s.recv(16).startswith(b"+PONG"):
                return Redis(port, proc)
        assert time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)
