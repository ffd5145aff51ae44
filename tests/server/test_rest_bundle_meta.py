"""A bundle's metadata is checked whole before anything is stored (issue 14, findings 1,
5 and 6), and a bad row already in the store (written by an older server that did not
check, or by hand) never breaks the API: the list skips it with one log line, GET says
410 with the reason, and its owner can still delete it, also after a restart."""

from __future__ import annotations

import hashlib
import json
import logging
import secrets
import sqlite3
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest
from test_rest_avatars import bundle_files, refused

if TYPE_CHECKING:
    from conftest import LiveServer


def with_meta(bundle: dict[str, bytes], **changes: Any) -> dict[str, bytes]:
    meta = json.loads(bundle["avatar.json"])
    for key, value in changes.items():
        if value is KeyError:
            meta.pop(key, None)
        else:
            meta[key] = value
    return {**bundle, "avatar.json": json.dumps(meta).encode()}


def with_source(bundle: dict[str, bytes], **changes: Any) -> dict[str, bytes]:
    source = json.loads(bundle["avatar.json"])["source"]
    return with_meta(bundle, source={**source, **changes})


def upload(c: httpx.Client, files: dict[str, bytes], name: str = "m") -> httpx.Response:
    return c.post("/api/avatars/bundle", files=bundle_files(files), data={"name": name})


# (what is changed, the field the 422 must name)
BAD_META: list[tuple[str, dict[str, Any], str]] = [
    ("source string", {"source": "xy"}, "source"),
    ("source number", {"source": 5}, "source"),
    ("source list", {"source": [1]}, "source"),
    ("source true", {"source": True}, "source"),
    ("version 2", {"version": 2}, "version"),
    ("unknown key", {"colour": "blue"}, "colour"),
    ("name a number", {"name": 7}, "name"),
    ("name too long", {"name": "x" * 300}, "name"),
    ("texture_size strings", {"texture_size": ["512", "512"]}, "texture_size"),
    ("files not hashes", {"files": {"texture.png": "abc"}}, "files"),
]
BAD_SOURCE: list[tuple[str, dict[str, Any], str]] = [
    ("pupils one point", {"pupils_px": [[1.0, 2.0]]}, "source.pupils_px"),
    ("pupils strings", {"pupils_px": [["1", "2"], [3, 4]]}, "source.pupils_px[0][0]"),
    ("photo_size zero", {"photo_size": [0, 10]}, "source.photo_size[0]"),
    ("scale_by other", {"scale_by": "ears"}, "source.scale_by"),
    ("eyes_closed other", {"eyes_closed": "painted"}, "source.eyes_closed"),
    ("nested extra", {"extra": {"a": [1]}}, "source"),
]


@pytest.mark.parametrize(
    ("edit", "change", "field"),
    [pytest.param(with_meta, c, f, id=i) for i, c, f in BAD_META]
    + [pytest.param(with_source, c, f, id=f"source: {i}") for i, c, f in BAD_SOURCE],
)
def test_bad_avatar_json_refused_naming_the_field_before_anything_is_stored(
    live_server: LiveServer,
    client: httpx.Client,
    astronaut_bundle: dict[str, bytes],
    edit: Callable[..., dict[str, bytes]],
    change: dict[str, Any],
    field: str,
) -> None:
    """avatar.json changed (``with_meta``) or its ``source`` (``with_source``): a 422
    naming the field, nothing stored, and the list still answers."""
    before = live_server.counts()
    err = refused(upload(client, edit(astronaut_bundle, **change)), 422, "bad_bundle")
    assert f"field '{field}" in err["message"], err
    assert live_server.counts() == before
    assert client.get("/api/avatars").status_code == 200


def test_non_finite_numbers_refused(
    live_server: LiveServer, client: httpx.Client, astronaut_bundle: dict[str, bytes]
) -> None:
    """NaN and Infinity are not JSON: refused in avatar.json, in uvset.json's steps and
    by PUT /uvset, so a served uvset.json always parses in a browser."""
    before = live_server.counts()
    meta = astronaut_bundle["avatar.json"].replace(b'"scale": ', b'"scale": NaN, "x": ')
    err = refused(upload(client, {**astronaut_bundle, "avatar.json": meta}), 422, "bad_bundle")
    assert "NaN" in err["message"]
    uv = json.loads(astronaut_bundle["uvset.json"])
    for bad in (b"NaN", b"Infinity", b"-Infinity"):
        uv_text = json.dumps({**uv, "steps": [{"op": "shift_all", "by": [0.1, 0.0]}]}).encode()
        uv_text = uv_text.replace(b"0.1", bad)
        refused(upload(client, {**astronaut_bundle, "uvset.json": uv_text}), 422)
    assert live_server.counts() == before
    made = upload(client, astronaut_bundle).json()
    auth = {"Authorization": f"Bearer {made['owner_token']}"}
    for steps in (
        '[{"op": "shift_all", "by": [NaN, 0]}]',
        '[{"op": "nudge", "vertices": [1], "by": [0, Infinity]}]',
        '[{"op": "shift_all", "by": [1e999, 0]}]',
    ):
        body = json.dumps({**uv, "steps": []}).replace('"steps": []', f'"steps": {steps}')
        r = client.put(
            f"/api/avatars/{made['id']}/uvset",
            content=body,
            headers={**auth, "content-type": "application/json"},
        )
        err = refused(r, 422, "bad_uvset")
        assert "steps[0]" in err["message"], err
    served = client.get(f"/api/avatars/{made['id']}/uvset")
    json.loads(served.text, parse_constant=lambda c: pytest.fail(f"served {c}"))
    asset = client.get(made["assets"]["uvset.json"])
    json.loads(asset.text, parse_constant=lambda c: pytest.fail(f"served {c}"))


def test_bad_step_records_refused(
    client: httpx.Client, astronaut_bundle: dict[str, bytes], live_server: LiveServer
) -> None:
    uv = json.loads(astronaut_bundle["uvset.json"])
    before = live_server.counts()
    for steps, says in (
        ([{"op": "explode"}], "'op' must be one of"),
        ([{"op": "clamp", "by": [0, 0]}], "exactly the keys"),
        ([{"op": "shift_strip", "strip": ["eyes"], "by": [0, 0]}], "unknown strip"),
        ([{"op": "nudge", "vertices": [10_000], "by": [0, 0]}], "vertex indices"),
        ([{"op": "shift_all", "by": [True, 0]}], "two finite numbers"),
        (["shift_all"], "must be an object"),
    ):
        files = {**astronaut_bundle, "uvset.json": json.dumps({**uv, "steps": steps}).encode()}
        err = refused(upload(client, files), 422, "bad_uvset")
        assert says in err["message"], err
    assert live_server.counts() == before


def test_deep_json_in_a_bundle_is_a_422(
    live_server: LiveServer, client: httpx.Client, astronaut_bundle: dict[str, bytes]
) -> None:
    before = live_server.counts()
    deep = b"[" * 100_000 + b"]" * 100_000
    for name in ("avatar.json", "uvset.json"):
        err = refused(upload(client, {**astronaut_bundle, name: deep}), 422, "bad_bundle")
        assert "nested 100000 levels deep" in err["message"], err
    deep_source = astronaut_bundle["avatar.json"].replace(
        b'"source": {', b'"source": {"deep": ' + b"[" * 50_000 + b"]" * 50_000 + b", "
    )
    refused(upload(client, {**astronaut_bundle, "avatar.json": deep_source}), 422, "bad_bundle")
    assert live_server.counts() == before


# -- rows already stored -----------------------------------------------------------------

# (label, SQL value of the meta column, of the uvset column; None: leave it)
BAD_ROWS: list[tuple[str, str | None, str | None]] = [
    ("source string", '{"format": "mien-avatar", "version": 1, "source": "xy"}', None),
    ("source number", '{"format": "mien-avatar", "version": 1, "source": 5}', None),
    ("source list", '{"format": "mien-avatar", "version": 1, "source": [1]}', None),
    ("source true", '{"format": "mien-avatar", "version": 1, "source": true}', None),
    ("pupils NaN", '{"source": {"pupils_px": [[NaN, 1], [2, 3]]}}', None),
    ("meta a list", "[1, 2]", None),
    ("meta not JSON", "{not json", None),
    ("meta deep", "[" * 5000 + "]" * 5000, None),
    ("uvset not JSON", None, "{"),
    ("uvset with NaN steps", None, '{"format": "mien-uvset", "steps": [{"by": [NaN, 0]}]}'),
]


def _clone(db: Path, avatar_id: str, new_id: str) -> dict[str, Any]:
    """A copy of a stored avatar under a new id and owner token, written as the store
    writes one (a row and its file links), straight into the file."""
    token = secrets.token_urlsafe(24)
    con = sqlite3.connect(db)
    try:
        with con:
            con.execute(
                "INSERT INTO avatars (id, name, owner_digest, created, texture_w, texture_h,"
                " uvset, meta) SELECT ?, ?, ?, created, texture_w, texture_h, uvset, meta"
                " FROM avatars WHERE id = ?",
                (new_id, new_id, hashlib.sha256(token.encode()).hexdigest(), avatar_id),
            )
            con.execute(
                "INSERT INTO avatar_files (avatar_id, name, sha256) SELECT ?, name, sha256"
                " FROM avatar_files WHERE avatar_id = ?",
                (new_id, avatar_id),
            )
    finally:
        con.close()
    return {"id": new_id, "owner_token": token}


def _spoil(db: Path, avatar_id: str, meta: str | None, uvset: str | None) -> None:
    con = sqlite3.connect(db)
    try:
        with con:
            if meta is not None:
                con.execute("UPDATE avatars SET meta = ? WHERE id = ?", (meta, avatar_id))
            if uvset is not None:
                con.execute("UPDATE avatars SET uvset = ? WHERE id = ?", (uvset, avatar_id))
    finally:
        con.close()


def _check_api(c: httpx.Client, bad: list[dict[str, Any]], good: dict[str, Any]) -> None:
    r = c.get("/api/avatars")
    assert r.status_code == 200, r.text
    assert [a["id"] for a in r.json()["avatars"]] == [good["id"]]
    for b in bad:
        err = refused(c.get(f"/api/avatars/{b['id']}"), 410, "unreadable_avatar")
        assert b["id"] in err["message"] and "delete" in err["message"]
        assert c.get(f"/api/avatars/{b['id']}/uvset").status_code == 410
    assert c.get(f"/api/avatars/{good['id']}").status_code == 200


def test_bad_stored_rows_never_break_the_api(
    server_factory: Any,
    tmp_path: Path,
    astronaut_bundle: dict[str, bytes],
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Each malformed shape in its own row, written straight into the database."""
    data = tmp_path / "old"
    srv = server_factory(data_dir=data)
    with srv.client() as c:
        good = upload(c, astronaut_bundle, "good").json()
    bad = [_clone(srv.db, good["id"], f"bad{k}") for k in range(len(BAD_ROWS))]
    for b, (_label, meta, uvset) in zip(bad, BAD_ROWS, strict=True):
        _spoil(srv.db, b["id"], meta, uvset)
    uv = json.loads(astronaut_bundle["uvset.json"])
    with srv.client() as c, caplog.at_level(logging.WARNING, "mien.server"):
        _check_api(c, bad, good)
        for b in bad:
            auth = {"Authorization": f"Bearer {b['owner_token']}"}
            refused(c.put(f"/api/avatars/{b['id']}/uvset", json=uv, headers=auth), 410)
    skips = [r.getMessage() for r in caplog.records if "skips avatar" in r.getMessage()]
    assert len(skips) == len(bad), skips  # one line per bad row per listing
    assert all("\n" not in m for m in skips)
    assert not [r for r in caplog.records if r.exc_info], "no traceback"
    srv.stop()
    srv = server_factory(data_dir=data)  # the same file, read by a fresh server
    with srv.client() as c:
        _check_api(c, bad, good)
        for b in bad:
            auth = {"Authorization": f"Bearer {b['owner_token']}"}
            r = c.delete(f"/api/avatars/{b['id']}", headers=auth)
            assert r.status_code == 204, r.text
            refused(c.get(f"/api/avatars/{b['id']}"), 404, "not_found")
        assert [a["id"] for a in c.get("/api/avatars").json()["avatars"]] == [good["id"]]
