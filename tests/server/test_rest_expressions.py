"""The expression library over REST: the shipped library, user-defined expressions made
of existing cues (validated, 409 on a duplicate), kept across restarts, and the version
rooms report changing with it. Each user-defined expression belongs to the avatar whose
owner token added it (issue 14, finding 3): a per-owner quota under the library's cap, so
one owner filling their quota does not block another's add, and DELETE by the owner."""

from __future__ import annotations

import asyncio
import sqlite3
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy.ext.asyncio import create_async_engine
from test_rest_avatars import bundle_files, refused

from mien_face.expressions import BUILTIN, default_library
from mien_server.store import migrate


def new_owner(c: httpx.Client, bundle: dict[str, bytes], name: str = "owner") -> dict[str, str]:
    """An avatar's owner token as the Authorization header expressions need."""
    r = c.post("/api/avatars/bundle", files=bundle_files(bundle), data={"name": name})
    assert r.status_code == 201, r.text
    return {"Authorization": f"Bearer {r.json()['owner_token']}", "X-Avatar": r.json()["id"]}


@pytest.fixture(scope="module")
def owner(live_server: Any, astronaut_bundle: dict[str, bytes]) -> dict[str, str]:
    with live_server.client() as c:
        return new_owner(c, astronaut_bundle)


def test_shipped_library(client: httpx.Client) -> None:
    body = client.get("/api/expressions").json()
    assert body["version"] == default_library().version
    assert body["names"] == list(BUILTIN) and body["custom"] == []
    assert body["library"]["name"] == "mien-expressions"


def test_add_expression_and_version_changes(client: httpx.Client, owner: dict[str, str]) -> None:
    room = client.post("/api/rooms", json={"name": "lib"}).json()
    before = client.get("/api/expressions").json()["version"]
    r = client.post(
        "/api/expressions",
        json={
            "name": "smirk",
            "cues": {"mouth_corners_raise": 0.5, "eyes_narrow": 0.3},
            "swell": 0.4,
            "wrinkle": 0.1,
        },
        headers=owner,
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["names"][-1] == "smirk" and body["custom"] == ["smirk"]
    assert body["version"] != before
    assert client.get("/api/expressions").json() == body
    assert client.get(f"/api/rooms/{room['id']}").json()["library_version"] == body["version"]
    for name in ("smirk", "happy"):
        body = {"name": name, "cues": {}}
        refused(client.post("/api/expressions", json=body, headers=owner), 409, "duplicate")


@pytest.mark.parametrize(
    ("body", "code"),
    [
        ({"name": "odd", "cues": {"no_such_cue": 1.0}}, "bad_expression"),
        ({"name": "Loud", "cues": {}}, "invalid_request"),
        ({"name": "big", "cues": {"brows_raise": 3.0}}, "bad_expression"),
        ({"name": "sw", "cues": {}, "swell": 5}, "invalid_request"),
        ({"name": "wr", "cues": {}, "wrinkle": "1"}, "invalid_request"),
        ({"name": "ex", "cues": {}, "extra": 1}, "invalid_request"),
        ({"cues": {}}, "invalid_request"),
    ],
)
def test_bad_expression_refused(
    client: httpx.Client, body: dict[str, Any], code: str, live_server: Any, owner: dict[str, str]
) -> None:
    before = live_server.counts()
    refused(client.post("/api/expressions", json=body, headers=owner), 422, code)
    assert live_server.counts() == before


def test_custom_expressions_survive_restart(
    server_factory: Any, tmp_path: Any, astronaut_bundle: dict[str, bytes]
) -> None:
    data = tmp_path / "lib"
    srv = server_factory(data_dir=data)
    with srv.client() as c:
        auth = new_owner(c, astronaut_bundle)
        body = {"name": "wry", "cues": {"lips_press": 1}}
        assert c.post("/api/expressions", json=body, headers=auth).status_code == 201
        version = c.get("/api/expressions").json()["version"]
    srv.stop()
    srv = server_factory(data_dir=data)
    with srv.client() as c:
        body = c.get("/api/expressions").json()
    assert body["custom"] == ["wry"] and body["version"] == version


# -- owners ------------------------------------------------------------------------------


def add(c: httpx.Client, name: str, auth: dict[str, str] | None) -> httpx.Response:
    return c.post(
        "/api/expressions", json={"name": name, "cues": {"brows_raise": 0.5}}, headers=auth or {}
    )


def test_adding_needs_an_avatars_owner_token(client: httpx.Client, live_server: Any) -> None:
    before = live_server.counts()
    refused(add(client, "anon", None), 401, "owner_token_required")
    refused(add(client, "anon", {"Authorization": "Bearer not-a-token"}), 401, "bad_owner_token")
    unknown = {"Authorization": "Bearer " + "A" * 32}  # an owner token's form, no avatar's
    refused(add(client, "anon", unknown), 403, "not_owner")
    assert live_server.counts() == before


def test_junk_fill_by_one_owner_does_not_block_another(
    server_factory: Any, astronaut_bundle: dict[str, bytes]
) -> None:
    """The issue's scenario: 248 junk POSTs from one owner. Its quota stops it (409 with
    the reason), and another owner still adds."""
    srv = server_factory()
    quota = srv.settings.max_expressions_per_owner
    with srv.client() as c:
        junk, other = new_owner(c, astronaut_bundle, "junk"), new_owner(c, astronaut_bundle)
        codes = [add(c, f"junk{k}", junk).status_code for k in range(248)]
        assert codes == [201] * quota + [409] * (248 - quota)
        err = refused(add(c, "junk999", junk), 409, "quota")
        assert str(quota) in err["message"] and "DELETE" in err["message"]
        assert add(c, "mine", other).status_code == 201
        # deleting one of its own gives the junk owner room for one more
        assert c.delete("/api/expressions/junk0", headers=junk).status_code == 200
        assert add(c, "junk-again", junk).status_code == 201
        assert srv.counts()["expressions"] == quota + 1


def test_the_librarys_own_cap_still_holds(
    server_factory: Any, astronaut_bundle: dict[str, bytes]
) -> None:
    """256 expressions in all (8 shipped): the last free place is taken, then 409."""
    srv = server_factory(max_expressions_per_owner=256)
    with srv.client() as c:
        owner = new_owner(c, astronaut_bundle)
    con = sqlite3.connect(srv.db)
    with con:  # 247 stored already (by many owners, say), straight into the table
        con.executemany(
            "INSERT INTO expressions (name, cues, swell, wrinkle, created, owner) VALUES "
            "(?, '{\"brows_raise\": 0.5}', 0, 0, '2026-01-01 00:00:00', 'someone')",
            [(f"x{k}",) for k in range(247)],
        )
    con.close()
    with srv.client() as c:
        assert add(c, "last-place", owner).status_code == 201
        err = refused(add(c, "one-too-many", owner), 409, "library_full")
        assert "256" in err["message"]


def test_delete_by_its_owner_only(
    client: httpx.Client, live_server: Any, astronaut_bundle: dict[str, bytes]
) -> None:
    mine, theirs = new_owner(client, astronaut_bundle), new_owner(client, astronaut_bundle)
    assert add(client, "gone-soon", mine).status_code == 201
    version = client.get("/api/expressions").json()["version"]
    refused(client.delete("/api/expressions/gone-soon"), 401, "owner_token_required")
    refused(client.delete("/api/expressions/gone-soon", headers=theirs), 403, "not_owner")
    bogus = {"Authorization": "Bearer nope"}
    refused(client.delete("/api/expressions/gone-soon", headers=bogus), 401, "bad_owner_token")
    unknown = {"Authorization": "Bearer " + "A" * 32}
    refused(client.delete("/api/expressions/gone-soon", headers=unknown), 403, "not_owner")
    refused(client.delete("/api/expressions/happy", headers=mine), 403, "builtin")
    refused(client.delete("/api/expressions/never-was", headers=mine), 404, "not_found")
    refused(client.delete("/api/expressions/Bad%20Name", headers=mine), 422)
    assert "gone-soon" in client.get("/api/expressions").json()["custom"]
    r = client.delete("/api/expressions/gone-soon", headers=mine)
    assert r.status_code == 200, r.text
    body = r.json()
    assert "gone-soon" not in body["custom"] and "gone-soon" not in body["names"]
    assert body["version"] != version and client.get("/api/expressions").json() == body
    refused(client.delete("/api/expressions/gone-soon", headers=mine), 404, "not_found")


def test_deleting_the_avatar_deletes_its_expressions(
    client: httpx.Client, astronaut_bundle: dict[str, bytes]
) -> None:
    mine, theirs = new_owner(client, astronaut_bundle), new_owner(client, astronaut_bundle)
    assert add(client, "mine-a", mine).status_code == 201
    assert add(client, "theirs-a", theirs).status_code == 201
    r = client.delete(f"/api/avatars/{mine['X-Avatar']}", headers=mine)
    assert r.status_code == 204, r.text
    custom = client.get("/api/expressions").json()["custom"]
    assert "mine-a" not in custom and "theirs-a" in custom


def test_operator_key_deletes_any(server_factory: Any, astronaut_bundle: dict[str, bytes]) -> None:
    srv = server_factory(api_key="operator-key")
    with srv.client(headers={"X-API-Key": "operator-key"}) as c:
        auth = new_owner(c, astronaut_bundle)
        assert add(c, "ops", {**auth, "X-API-Key": "operator-key"}).status_code == 201
    with srv.client() as c:
        refused(c.delete("/api/expressions/ops", headers={"X-API-Key": "wrong"}), 401)
        r = c.delete("/api/expressions/ops", headers={"X-API-Key": "operator-key"})
        assert r.status_code == 200, r.text
        assert r.json()["custom"] == []


async def _upgrade(db: Path, revision: str) -> None:
    engine = create_async_engine(f"sqlite+aiosqlite:///{db}")
    try:
        await migrate.upgrade(engine, revision)
    finally:
        await engine.dispose()


def test_expressions_stored_before_owners_survive_the_migration(
    tmp_path: Path, server_factory: Any, astronaut_bundle: dict[str, bytes]
) -> None:
    """A database at the schema before owners (0002) with a custom expression: the new
    server keeps it (owner null), no owner token deletes it, the operator's key does."""
    data = tmp_path / "old"
    data.mkdir()
    db = data / "mien.db"
    asyncio.run(_upgrade(db, "0002"))
    con = sqlite3.connect(db)
    with con:
        con.execute(
            "INSERT INTO expressions (name, cues, swell, wrinkle, created) VALUES "
            "('legacy', '{\"brows_raise\": 1.0}', 0, 0, '2026-01-01 00:00:00')"
        )
    con.close()
    srv = server_factory(data_dir=data, api_key="k")
    assert srv.db == db
    with srv.client(headers={"X-API-Key": "k"}) as c:
        assert c.get("/api/expressions").json()["custom"] == ["legacy"]
        auth = new_owner(c, astronaut_bundle)
    with srv.client() as c:  # an owner token, no operator key: not its expression
        refused(c.delete("/api/expressions/legacy", headers=auth), 403, "not_owner")
        assert c.delete("/api/expressions/legacy", headers={"X-API-Key": "k"}).status_code == 200
        assert c.get("/api/expressions").json()["custom"] == []
