"""A redis-server of the test's own (never the shared 127.0.0.1:6379): on a free port of
127.0.0.1, nothing kept on disk, DEBUG allowed from localhost, spoken to over a raw socket
(RESP). For the cluster and deploy tests and bench/cluster_bench.py; importable as
``redis_process`` wherever ``tests`` is on ``sys.path`` (see serve_process)."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from serve_process import need_program


def redis_binary() -> str:
    """redis-server's path; a skip without it (a failure under CI=true)."""
    return need_program("redis-server", "apt-get install redis-server")


@dataclass
class RedisServer:
    """redis-server on ``port``, its log and working folder in ``workdir``; ``start``
    again after ``shutdown`` restarts it on the same port."""

    port: int
    workdir: Path
    proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    @property
    def log(self) -> Path:
        return self.workdir / f"redis-{self.port}.log"

    def start(self) -> RedisServer:
        args = [
            redis_binary(),
            "--port", str(self.port),
            "--bind", "127.0.0.1",
            "--save", "",
            "--appendonly", "no",
            "--enable-debug-command", "local",
            "--dir", str(self.workdir),
        ]  # fmt: skip
        with self.log.open("ab") as out:  # the child holds its own copy
            self.proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"redis-server exited: {self.log.read_text()[-2000:]}")
            with contextlib.suppress(OSError):
                if self.command("PING") == "PONG":
                    return self
            time.sleep(0.02)
        raise RuntimeError(f"redis-server did not start: {self.log.read_text()[-2000:]}")

    def command(self, *args: str, timeout: float = 5.0) -> Any:
        """One command over a raw socket (RESP), the reply decoded simply."""
        out = b"*%d\r\n" % len(args) + b"".join(
            b"$%d\r\n%s\r\n" % (len(a.encode()), a.encode()) for a in args
        )
        with socket.create_connection(("127.0.0.1", self.port), timeout=timeout) as s:
            s.sendall(out)
            f = s.makefile("rb")
            return _resp(f)

    def shutdown(self) -> None:
        """SHUTDOWN NOSAVE: the server exits and keeps nothing."""
        with contextlib.suppress(OSError):
            self.command("SHUTDOWN", "NOSAVE")
        if self.proc is not None:
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


def _resp(f: Any) -> Any:
    line = f.readline()
    if not line:
        raise OSError("connection closed")
    kind, rest = line[:1], line[1:-2]
    if kind == b"+":
        return rest.decode()
    if kind == b"-":
        raise RuntimeError(rest.decode())
    if kind == b":":
        return int(rest)
    if kind == b"$":
        n = int(rest)
        if n < 0:
            return None
        data = f.read(n + 2)[:-2]
        return data.decode(errors="replace")
    if kind == b"*":
        n = int(rest)
        return None if n < 0 else [_resp(f) for _ in range(n)]
    raise OSError(f"bad reply {line!r}")
