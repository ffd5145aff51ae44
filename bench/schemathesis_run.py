"""Run schemathesis against a real ``mien serve`` and its /openapi.json.

    .venv/bin/python bench/schemathesis_run.py [--mode default|api-key|both]
        [--max-examples N] [--max-time S] [--runs N] [extra st options]

Starts ``mien serve`` on a free port with a fresh data folder — as configured by default
(no API key), or with ``MIEN_API_KEY`` set and sent (so the declared API-key security is
enforced and checked), or one after the other (``both``, the default) — and runs ``st run
--checks all`` with no check excluded, the project's configuration
(bench/schemathesis.toml: the 422s a face photo may rightly get) and hooks
(bench/schemathesis_hooks.py: real face photos for the photo fields). The document's
OpenAPI links (server/mien_server/openapi_doc.py) take the stateful phase from a created
avatar or room to the routes its owner token or room key opens. ``--runs N`` repeats each
mode N times, each on a fresh server with schemathesis' own random seed, and ends with
one line per mode: how many runs passed and the seeds of those that did not (rerun one
with ``--seed S``). Exits non-zero when any schemathesis run does."""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

API_KEY = "schemathesis-key"
HERE = Path(__file__).resolve().parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_ready(url: str, proc: subprocess.Popen[bytes], timeout: float = 120.0) -> bool:
    """True once ``url`` answers /healthz; False when ``proc`` exits first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{url}/healthz", timeout=1.0).status_code == 200:
                return proc.poll() is None
        time.sleep(0.1)
    raise SystemExit("mien serve did not become ready")


def start_server(data: str, env: dict[str, str]) -> tuple[subprocess.Popen[bytes], str]:
    """``mien serve`` on a free port; a start that loses its port to another process
    (free_port's race, on a busy machine) is tried again on another."""
    for attempt in range(3):
        port = free_port()
        log = Path(data) / f"serve{attempt}.log"
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-m", "mien_cli", "serve", "--port", str(port), "--data", data],
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        url = f"http://127.0.0.1:{port}"
        if wait_ready(url, proc):
            return proc, url
        print(
            f"mien serve exited with {proc.returncode}:\n{log.read_text()[-2000:]}",
            file=sys.stderr,
            flush=True,
        )
    raise SystemExit("mien serve did not start (3 tries)")


def run_once(
    st: str, api_key: str | None, args: argparse.Namespace, extra: list[str]
) -> tuple[int, str]:
    """One st run on a fresh server: (its exit status, its seed)."""
    with tempfile.TemporaryDirectory(prefix="mien-st-") as data:
        env = {k: v for k, v in os.environ.items() if k != "MIEN_API_KEY"}
        if api_key:
            env["MIEN_API_KEY"] = api_key
        proc, url = start_server(data, env)
        try:
            cmd = [
                st,
                "--config-file",
                str(HERE / "schemathesis.toml"),
                "run",
                f"{url}/openapi.json",
                "--checks",
                "all",
                "--max-examples",
                str(args.max_examples),
                "--workers",
                args.workers,
                # a fit of a real photo takes a few seconds, more on a busy machine
                "--request-timeout",
                "60",
                *(["--max-time", str(args.max_time)] if args.max_time else []),
                *(["-H", f"X-API-Key: {api_key}"] if api_key else []),
                *extra,
            ]
            print(
                f"== {'MIEN_API_KEY set' if api_key else 'default server (no API key)'}: "
                f"{' '.join(cmd[1:])}",
                flush=True,
            )
            hooks_env = {**os.environ, "SCHEMATHESIS_HOOKS": "schemathesis_hooks"}
            hooks_env["PYTHONPATH"] = os.pathsep.join(
                p for p in (str(HERE), os.environ.get("PYTHONPATH", "")) if p
            )
            out = subprocess.Popen(cmd, env=hooks_env, stdout=subprocess.PIPE, text=True)
            assert out.stdout is not None
            seed = ""
            for line in out.stdout:
                sys.stdout.write(line)
                if not seed and line.strip().startswith("Seed:"):
                    seed = line.split(":", 1)[1].strip()
            sys.stdout.flush()
            return out.wait(), seed or "?"
        finally:
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=("default", "api-key", "both"), default="both")
    ap.add_argument("--max-examples", type=int, default=50)
    ap.add_argument("--max-time", type=int, default=None, help="seconds per server run")
    # One worker: with two, schemathesis parses lambda sources (through Hypothesis) in two
    # threads at once, and CPython 3.11 before 3.11.8 shares the AST constructor's recursion
    # counter between threads (python/cpython#106905): "AST constructor recursion depth
    # mismatch", a Runtime Error that depends on the seed. Seen in CI with seed
    # 143956725581160264935695482774980196502.
    ap.add_argument("--workers", default="1")
    ap.add_argument("--runs", type=int, default=1, help="runs per mode, each on a fresh server")
    args, extra = ap.parse_known_args(argv)
    st = shutil.which("st", path=str(Path(sys.executable).parent)) or shutil.which("st")
    if st is None:
        print("schemathesis is not installed (pip install schemathesis)", file=sys.stderr)
        return 2
    modes: dict[str, list[str | None]] = {
        "default": [None],
        "api-key": [API_KEY],
        "both": [None, API_KEY],
    }
    keys = modes[args.mode]
    status = 0
    tally = []
    for key in keys:
        failed: list[str] = []
        for _ in range(args.runs):
            code, seed = run_once(st, key, args, extra)
            if code:
                failed.append(f"{seed} (exit {code})")
            status = code or status
        mode = "MIEN_API_KEY set" if key else "default server"
        passed = args.runs - len(failed)
        tally.append(
            f"== {mode}: {passed} of {args.runs} runs passed"
            + (f"; failed with seeds {', '.join(failed)}" if failed else "")
        )
    if args.runs > 1 or len(keys) > 1:
        print("\n".join(tally), flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main())
