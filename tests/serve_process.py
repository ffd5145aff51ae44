"""``mien serve`` as a child process, the real command line, for every test folder and
bench/cluster_bench.py: ``ServeProcess.spawn`` starts ``python -m mien_cli serve --port PORT --data
DIR`` on a free port of 127.0.0.1 with its stdout and stderr in a log file, and the
object waits for it (``/healthz`` or ``/readyz`` 200), signals it (SIGTERM: the drain;
SIGINT: stop at once; SIGKILL) and reads its log and exit code.

Importable as ``serve_process`` wherever ``tests`` is on ``sys.path``: pytest puts it
there (``pythonpath`` in pyproject.toml, in every xdist worker too); for
bench/cluster_bench.py, which puts only tests/cluster there, cluster_helpers adds it."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

import httpx
import pytest

# exactly what a user runs
SERVE = [sys.executable, "-m", "mien_cli", "serve"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def need_program(name: str, install: str, *paths: str) -> str:
    """The path of program ``name`` (on PATH, else the first of ``paths`` that runs); a
    skip without it, a failure under CI=true, saying ``install``."""
    found = shutil.which(name) or next((p for p in paths if os.access(p, os.X_OK)), None)
    if found is None:
        msg = f"{name} is not installed ({install})"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    return found


def settings_env(settings: Mapping[str, str]) -> dict[str, str]:
    """``{"drain_s": "4"}`` -> ``{"MIEN_DRAIN_S": "4"}``: settings as ``mien serve`` reads
    them from its environment."""
    return {f"MIEN_{k.upper()}": v for k, v in settings.items()}


def without_mien(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """This process's environment (or ``environ``) without any MIEN_* variable."""
    base = os.environ if environ is None else environ
    return {k: v for k, v in base.items() if not k.startswith("MIEN_")}


def end(proc: subprocess.Popen[Any], sig: int = signal.SIGTERM, grace: float = 15.0) -> None:
    """Send ``sig`` to a child still running, wait ``grace`` seconds for it, then SIGKILL
    it (and reap it)."""
    if proc.poll() is not None:
        return
    proc.send_signal(sig)
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


@dataclass
class ServeProcess:
    """One ``mien serve`` child. ``url`` (the same as ``http``) is its HTTP base,
    ``ws_url`` its websocket base."""

    name: str
    data_dir: Path
    port: int
    proc: subprocess.Popen[bytes]
    log: Path
    ready_path: str = "/healthz"  # what wait_ready polls for a 200
    stop_signal: int = signal.SIGTERM  # what stop() sends first (SIGTERM drains)
    # how to start it again on another port (set when spawn chose the port: another
    # worker's server can take a free port between free_port() and the child's bind)
    respawn: Callable[[int], subprocess.Popen[bytes]] | None = None

    @classmethod
    def spawn(
        cls,
        data_dir: Path,
        log: Path,
        *,
        name: str = "mien serve",
        port: int | None = None,
        args: Sequence[str] = (),
        env: Mapping[str, str] | None = None,
        settings: Mapping[str, str] | None = None,
        ready_path: str = "/healthz",
        stop_signal: int = signal.SIGTERM,
        preexec_fn: Callable[[], Any] | None = None,
        append: bool = False,
    ) -> Self:
        """Start it (not waited for: ``wait_ready``). Its environment is ``env`` (default:
        this process's) and then ``settings`` as MIEN_* variables (``settings_env``); its
        output replaces ``log`` (``append``: goes on after what is there, for a restart);
        ``args`` follow ``--data DIR`` on its command line."""
        chosen = port is None
        port = port or free_port()
        child_env = dict(os.environ if env is None else env)
        child_env.update(settings_env(settings or {}))

        def start(port: int, mode: str = "ab" if append else "wb") -> subprocess.Popen[bytes]:
            with log.open(mode) as out:  # the child holds its own copy
                return subprocess.Popen(
                    [*SERVE, "--port", str(port), "--data", str(data_dir), *args],
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    env=child_env,
                    preexec_fn=preexec_fn,  # test_http_guard: setrlimit, nothing more
                )

        respawn = (lambda port: start(port, "ab")) if chosen else None
        return cls(name, data_dir, port, start(port), log, ready_path, stop_signal, respawn)

    @property
    def http(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def url(self) -> str:
        return self.http

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    @property
    def pid(self) -> int:
        return self.proc.pid

    def text(self, tail: int | None = 4000) -> str:
        """The last ``tail`` characters of its log (None: all of it)."""
        text = self.log.read_text(errors="replace")
        return text if tail is None else text[-tail:]

    def log_bytes(self) -> int:
        return self.log.stat().st_size

    def readyz(self) -> tuple[int, dict[str, Any]]:
        r = httpx.get(self.http + "/readyz", timeout=2.0)
        return r.status_code, r.json()

    def wait_ready(self, timeout: float = 150.0) -> None:
        """Until ``ready_path`` answers 200; RuntimeError, with the log's tail, if the
        process exits first or ``timeout`` passes."""
        deadline = time.monotonic() + timeout
        tries = 3
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                busy = self.proc.returncode == 2 and "is busy" in self.text(600)
                if busy and self.respawn is not None and tries > 0:
                    tries -= 1
                    self.port = free_port()
                    self.proc = self.respawn(self.port)
                    continue
                raise RuntimeError(f"{self.name} exited {self.proc.returncode}: {self.text()}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.http + self.ready_path, timeout=1.0).status_code == 200:
                    return
            time.sleep(0.05)
        raise RuntimeError(
            f"{self.name}: no 200 from {self.ready_path} in {timeout} s: {self.text()}"
        )

    def sigterm(self) -> float:
        """Send SIGTERM (the drain); returns the monotonic time it was sent."""
        os.kill(self.proc.pid, signal.SIGTERM)
        return time.monotonic()

    def kill(self) -> None:
        """kill -9, and reap it."""
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self, grace: float = 15.0) -> None:
        """``stop_signal``, then SIGKILL after ``grace`` seconds (nothing if it has
        exited)."""
        end(self.proc, self.stop_signal, grace)
