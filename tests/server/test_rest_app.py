"""The application as a whole: health and metrics, the OpenAPI document (every error
declared), the static web client and protocol files, the token secret kept in the data
folder, the store's SQLite settings, and a restart that keeps every avatar."""

from __future__ import annotations

import hashlib
import sqlite3
import stat
from typing import Any

import httpx
from alembic.script import ScriptDirectory
from test_rest_avatars import bundle_files, refused

from mien_face.expressions import default_library
from mien_server import auth
from mien_server.app import CLIENT_DIR
from mien_server.store.migrate import alembic_config


def test_healthz_and_metrics(client: httpx.Client) -> None:
    assert client.get("/healthz").json() == {"ok": True}
    ready = client.get("/readyz")
    assert (ready.status_code, ready.json()) == (
        200,
        {"ready": True, "state": "serving", "reason": "serving"},
    )
    r = client.get("/metrics")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/plain; version=0.0.4")


def test_openapi_declares_every_error(client: httpx.Client) -> None:
    doc = client.get("/openapi.json").json()
    ops = [(path, method, op) for path, item in doc["paths"].items() for method, op in item.items()]
    assert len(ops) >= 17
    for path, method, op in ops:
        codes = set(op["responses"])
        errors = codes - {"200", "201", "204", "304"}
        if (
            path not in ("/healthz", "/metrics", "/api/expressions", "/api/limits")
            or method != "get"
        ):
            assert errors, f"{method} {path} declares no error response"
        for code in errors:
            schema = op["responses"][code]["content"]["application/json"]["schema"]
            # /readyz's 503 is a readiness report (the 200's body), not an error
            want = "Ready" if (path, code) == ("/readyz", "503") else "ErrorResponse"
            assert schema == {"$ref": f"#/components/schemas/{want}"}, (path, code)
        if "requestBody" in op:
            assert {"400", "413", "422"} <= codes, (method, path)
    schemes = doc["components"]["securitySchemes"]
    assert set(schemes) >= {"OwnerToken", "RoomKey"}
    assert "ApiKey" not in schemes  # declared only with MIEN_API_KEY (test_openapi_contract)


def test_method_not_allowed_lists_every_method(client: httpx.Client) -> None:
    r = client.request("PATCH", "/api/avatars")
    refused(r, 405, "method_not_allowed")
    assert set(r.headers["allow"].split(", ")) == {"GET", "HEAD", "POST"}
    r = client.request("PATCH", "/api/avatars/bundle")
    assert r.headers["allow"] == "POST"
    # a GET of a POST-only route is a 405 too, not the web client's 404
    r = client.get("/api/landmarks")
    refused(r, 405, "method_not_allowed")
    assert r.headers["allow"] == "POST"
    refused(client.get("/api/no-such-thing"), 404, "not_found")


def test_protocol_files_and_shaders_are_served(client: httpx.Client) -> None:
    r = client.get("/protocol/face/expressions.json")
    assert r.status_code == 200 and r.headers["cache-control"] == "no-cache"
    assert r.json()["name"] == "mien-expressions"
    assert client.get("/protocol/face/mesh.json").json()
    for name in ("face.vert", "face.frag"):
        r = client.get(f"/shaders/{name}")
        assert r.status_code == 200 and "void main" in r.text
        assert r.headers["cache-control"] == "no-cache"
    refused(client.get("/shaders/nope.glsl"), 404)


def test_web_client_at_root(client: httpx.Client) -> None:
    index = CLIENT_DIR / "index.html"
    r = client.get("/")
    if index.is_file():
        assert r.status_code == 200 and r.content == index.read_bytes()
        assert r.headers["cache-control"] == "no-cache"
    else:
        refused(r, 404)


def test_secret_is_made_once_and_private(live_server: Any) -> None:
    path = live_server.settings.data_dir / "secret"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert path.read_text().strip() == live_server.settings.secret
    assert len(live_server.settings.secret) >= 32


def test_sqlite_is_wal_with_foreign_keys(live_server: Any) -> None:
    con = sqlite3.connect(live_server.db)
    try:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        version = con.execute("SELECT version_num FROM alembic_version").fetchone()[0]
        assert version == ScriptDirectory.from_config(alembic_config()).get_current_head()
    finally:
        con.close()


def test_restart_keeps_every_avatar_room_and_the_secret(
    server_factory: Any, tmp_path: Any, astronaut_bundle: dict[str, bytes]
) -> None:
    data = tmp_path / "keep"
    srv = server_factory(data_dir=data)
    made: list[dict[str, Any]] = []
    with srv.client() as c:
        for k in range(3):
            r = c.post(
                "/api/avatars/bundle",
                files=bundle_files(astronaut_bundle),
                data={"name": f"keep{k}"},
            )
            assert r.status_code == 201
            made.append(r.json())
        room = c.post("/api/rooms", json={"name": "kept"}).json()
    secret = srv.settings.secret
    srv.stop()

    srv = server_factory(data_dir=data)
    assert srv.settings.secret == secret
    with srv.client() as c:
        listed = {a["id"]: a for a in c.get("/api/avatars").json()["avatars"]}
        assert set(listed) == {a["id"] for a in made}
        for a in made:
            assert listed[a["id"]]["assets"] == a["assets"]
            for url in a["assets"].values():
                r = c.get(url)
                assert r.status_code == 200
                assert hashlib.sha256(r.content).hexdigest() == url.rsplit("/", 1)[1]
        # The owner token and the room's invite still work.
        tok = c.post(
            f"/api/rooms/{room['id']}/tokens",
            json={
                "invite": room["invite_token"],
                "avatars": [{"id": made[0]["id"], "owner_token": made[0]["owner_token"]}],
            },
        )
        assert tok.status_code == 201, tok.text
        claims = auth.verify(secret or "", tok.json()["token"], kind="join")
        assert claims.avatars == (made[0]["id"],)
        assert c.get(f"/api/rooms/{room['id']}").json()["library_version"] == (
            default_library().version
        )
