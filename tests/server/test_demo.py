"""``python -m mien_server.demo``: seeds the demo room with the two sample portraits and
three synthetic faces, serves them, prints working links; a rerun makes nothing new."""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import httpx

from mien_server import auth


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_demo_seeds_serves_and_is_idempotent(tmp_path: Path) -> None:
    data = tmp_path / "demo"
    port = free_port()
    log = tmp_path / "demo.log"
    proc = subprocess.Popen(
        [sys.executable, "-m", "mien_server.demo", "--port", str(port), "--data", str(data)],
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            assert proc.poll() is None, log.read_text()
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                    break
            time.sleep(0.2)
        with httpx.Client(base_url=url) as c:
            assert c.get("/api/rooms/demo").json()["name"] == "demo"
            names = {a["name"] for a in c.get("/api/avatars").json()["avatars"]}
            assert names == {
                "Eileen (astronaut)",
                "Grace Hopper",
                "Synthetic 1",
                "Synthetic 2",
                "Synthetic 3",
            }
            text = log.read_text()
            invite = next(line.split()[-1] for line in text.splitlines() if "invite=" in line)
            assert invite.startswith(f"{url}/#room=demo&invite=")
            frag = parse_qs(urlparse(invite).fragment)
            r = c.post("/api/rooms/demo/tokens", json={"invite": frag["invite"][0]})
            assert r.status_code == 201, r.text
    finally:
        proc.terminate()
        proc.wait(15)

    state = json.loads((data / "demo.json").read_text())
    # owner tokens as the REST API mints them: bound to their avatar's id by the secret
    secret = (data / "secret").read_text().strip()
    for a in state["avatars"].values():
        assert auth.owner_token_bound(secret, a["id"], a["owner_token"]), a
        assert not auth.owner_token_bound(secret, a["id"] + "x", a["owner_token"])
    again = subprocess.run(
        [sys.executable, "-m", "mien_server.demo", "--data", str(data), "--seed-only"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert again.returncode == 0, again.stderr
    assert "made" not in again.stdout
    assert json.loads((data / "demo.json").read_text())["avatars"] == state["avatars"]
    assert (data / "demo.json").stat().st_mode & 0o777 == 0o600
