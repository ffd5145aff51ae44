"""Owner-only routes check the credential before the resource (issue 14, ST401): a
missing or malformed owner token is 401 whatever the avatar id, a wrong one 403 whether
or not the avatar exists, and only the holder of the avatar's own owner token (bound to
its id by the server's secret) is told, once it is deleted, that it is gone (404). These
are the probes schemathesis' ignored_auth check sends after a stateful DELETE, by hand,
against a real server; an owner token from before tokens were bound, and one minted under
an earlier MIEN_SECRET, still open their avatar."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest

from mien_server import auth
from mien_server.routers.images import load_bundle
from mien_server.store import Store

if TYPE_CHECKING:
    from conftest import LiveServer

# What schemathesis sends as a wrong bearer token
PROBE = {"Authorization": "Bearer SCHEMATHESIS-INVALID-VALUE"}
# An owner token's form (the unbound one), but nobody's
UNKNOWN = {"Authorization": "Bearer " + "A" * 32}
UNKNOWN_BOUND_FORM = {"Authorization": "Bearer " + auth.owner_token("not-the-secret", "x")}


def bundle_files(files: dict[str, bytes]) -> list[tuple[str, tuple[str, bytes, str]]]:
    return [("files", (name, data, "application/octet-stream")) for name, data in files.items()]


def make(c: httpx.Client, bundle: dict[str, bytes]) -> dict[str, Any]:
    r = c.post("/api/avatars/bundle", files=bundle_files(bundle))
    assert r.status_code == 201, r.text
    body = dict(r.json())
    body["auth"] = {"Authorization": f"Bearer {body['owner_token']}"}
    return body


def status(r: httpx.Response) -> tuple[int, str]:
    return r.status_code, r.json()["error"]["code"]


def owner_requests(c: httpx.Client, avatar_id: str, uv: dict[str, Any], headers: Any) -> list[Any]:
    """Each owner-only route of ``avatar_id``, answered with ``headers``."""
    png = ("m.png", b"\x89PNG\r\n\x1a\n", "image/png")
    return [
        c.delete(f"/api/avatars/{avatar_id}", headers=headers),
        c.put(f"/api/avatars/{avatar_id}/uvset", json=uv, headers=headers),
        c.put(f"/api/avatars/{avatar_id}/images/closed", files={"file": png}, headers=headers),
    ]


def test_minted_owner_tokens_are_bound_to_their_avatar(
    client: httpx.Client, live_server: LiveServer, astronaut_bundle: dict[str, bytes]
) -> None:
    a = make(client, astronaut_bundle)
    secret = live_server.settings.secret
    assert secret
    token = a["owner_token"]
    assert token.startswith(auth.OWNER_PREFIX) and auth.owner_token_well_formed(token)
    assert auth.owner_token_bound(secret, a["id"], token)
    assert not auth.owner_token_bound(secret, a["id"] + "x", token)
    assert not auth.owner_token_bound(secret + "x", a["id"], token)
    # a changed character anywhere is no longer bound
    for i in range(len(auth.OWNER_PREFIX), len(token)):
        if token[i] != ".":
            flipped = token[:i] + ("A" if token[i] != "A" else "B") + token[i + 1 :]
            assert not auth.owner_token_bound(secret, a["id"], flipped)


def test_credential_is_checked_before_the_avatar_is_looked_up(
    client: httpx.Client, astronaut_bundle: dict[str, bytes]
) -> None:
    a, b = make(client, astronaut_bundle), make(client, astronaut_bundle)
    uv = client.get(f"/api/avatars/{a['id']}/uvset").json()
    # before the delete, after it, and for an id that never was: the same refusals
    gone = a["id"]
    for when in ("before", "after"):
        for avatar_id in (gone, "never-was"):
            for r in owner_requests(client, avatar_id, uv, None):
                assert status(r) == (401, "owner_token_required"), (when, avatar_id, r.text)
            for r in owner_requests(client, avatar_id, uv, PROBE):
                assert status(r) == (401, "bad_owner_token"), (when, avatar_id, r.text)
                assert "owner token" in r.json()["error"]["message"]
            for headers in (UNKNOWN, UNKNOWN_BOUND_FORM, b["auth"]):
                for r in owner_requests(client, avatar_id, uv, headers):
                    assert status(r) == (403, "not_owner"), (when, avatar_id, r.text)
        if when == "before":
            assert client.delete(f"/api/avatars/{gone}", headers=a["auth"]).status_code == 204
    # its owner is told plainly that it is gone, by every owner-only route
    for r in owner_requests(client, gone, uv, a["auth"]):
        assert status(r) == (404, "not_found"), r.text
        assert "deleted" in r.json()["error"]["message"]
    # ... and when minting a join token for it
    room = client.post("/api/rooms", json={"name": "after"}).json()
    key = {"X-Room-Key": room["room_key"]}
    claim = [{"id": gone, "owner_token": a["owner_token"]}]
    r = client.post(f"/api/rooms/{room['id']}/tokens", json={"avatars": claim}, headers=key)
    assert status(r) == (404, "not_found"), r.text
    # the other avatar is untouched
    assert client.delete(f"/api/avatars/{b['id']}", headers=b["auth"]).status_code == 204


def test_room_key_is_checked_before_the_room_is_looked_up(client: httpx.Client) -> None:
    for path in ("invites", "tokens"):
        r = client.post(f"/api/rooms/never-was/{path}", json={})
        assert status(r) == (401, "room_key_required"), r.text
    for r in (
        client.delete("/api/rooms/never-was/tokens"),
        client.delete("/api/rooms/never-was/tokens/some-jti"),
    ):
        assert status(r) == (401, "room_key_required"), r.text
    r = client.post("/api/rooms/never-was/invites", headers={"X-Room-Key": "k"})
    assert status(r) == (404, "not_found"), r.text


def _store_unbound(data_dir: Path, bundle: dict[str, bytes]) -> tuple[str, str]:
    """An avatar stored the way the store mints tokens itself (``mien demo``, and every
    avatar from before owner tokens were bound): (id, owner token)."""

    async def go() -> tuple[str, str]:
        store = Store(f"sqlite+aiosqlite:///{data_dir / 'mien.db'}")
        await store.open()
        try:
            f = load_bundle(bundle, name="legacy", max_pixels=4_000_000)
            rec, token = await store.create_avatar(
                "legacy", f.files, uvset=f.uvset, meta=f.meta, texture_size=f.texture_size
            )
            return rec.id, token
        finally:
            await store.close()

    return asyncio.run(go())


def test_unbound_tokens_and_an_earlier_secret_still_open_their_avatar(
    server_factory: Any, tmp_path: Path, astronaut_bundle: dict[str, bytes]
) -> None:
    data = tmp_path / "data"
    first = server_factory(data_dir=data, secret="first-secret-" + "x" * 32)
    with first.client() as c:
        minted = make(c, astronaut_bundle)
        kept = make(c, astronaut_bundle)
    first.stop()
    legacy_id, legacy_token = _store_unbound(data, astronaut_bundle)
    assert auth.owner_token_well_formed(legacy_token)
    assert not legacy_token.startswith(auth.OWNER_PREFIX)
    srv = server_factory(data_dir=data, secret="second-secret-" + "y" * 32)
    with srv.client() as c:
        # the stored digest is what opens an avatar: both still delete theirs
        for avatar_id, token in ((legacy_id, legacy_token), (minted["id"], minted["owner_token"])):
            bearer = {"Authorization": f"Bearer {token}"}
            r = c.delete(f"/api/avatars/{avatar_id}", headers=bearer)
            assert r.status_code == 204, r.text
            # deleted, and no bound token to tell its owner by: refused as any other
            assert status(c.delete(f"/api/avatars/{avatar_id}", headers=bearer)) == (
                403,
                "not_owner",
            )
        # a token minted under the first secret still mints join tokens for its avatar
        room = c.post("/api/rooms", json={"name": "r"}).json()
        claim = [{"id": kept["id"], "owner_token": kept["owner_token"]}]
        r = c.post(
            f"/api/rooms/{room['id']}/tokens",
            json={"avatars": claim},
            headers={"X-Room-Key": room["room_key"]},
        )
        assert r.status_code == 201 and r.json()["avatars"] == [kept["id"]], r.text


@pytest.mark.parametrize("api_key", [None, "k" * 32])
def test_the_document_says_it(server_factory: Any, api_key: str | None) -> None:
    srv = server_factory(api_key=api_key)
    with srv.client() as c:
        doc = c.get("/openapi.json").json()
    paths = doc["paths"]
    for path, method in (
        ("/api/avatars/{avatar_id}", "delete"),
        ("/api/avatars/{avatar_id}/uvset", "put"),
        ("/api/avatars/{avatar_id}/images/{image}", "put"),
    ):
        op = paths[path][method]
        assert op["security"] == [{"OwnerToken": []}]
        text = {s: op["responses"][s]["description"] for s in ("401", "403", "404")}
        assert "whatever the id" in text["401"] and "bad_owner_token" in text["401"]
        assert "whether or not the avatar exists" in text["403"]
        assert "its own owner token" in text["404"]
    for path, method in (
        ("/api/rooms/{room_id}/invites", "post"),
        ("/api/rooms/{room_id}/tokens", "delete"),
        ("/api/rooms/{room_id}/tokens/{jti}", "delete"),
    ):
        assert (
            "before the room is looked up" in paths[path][method]["responses"]["401"]["description"]
        )
    # every credential a route needs is in one requirement (OpenAPI: all of them); the
    # alternatives are listed apart
    add = paths["/api/expressions"]["post"]["security"]
    delete = paths["/api/expressions/{name}"]["delete"]["security"]
    if api_key:
        assert add == [{"ApiKey": [], "OwnerToken": []}]
        assert delete == [{"OwnerToken": []}, {"ApiKey": []}]
    else:
        assert add == [{"OwnerToken": []}]
        assert delete == [{"OwnerToken": []}]
    assert paths["/api/rooms/{room_id}/tokens"]["post"]["security"] == [{"RoomKey": []}, {}]


def test_operator_key_and_owner_token_on_expressions(
    server_factory: Any, astronaut_bundle: dict[str, bytes]
) -> None:
    """With MIEN_API_KEY: adding needs the key and an owner token (both); deleting takes
    either, and a missing or malformed owner token is 401 before the name is looked up."""
    srv = server_factory(api_key="k" * 32)
    op = {"X-API-Key": "k" * 32}
    body = {"name": "both-needed", "cues": {"brows_raise": 0.5}}
    with srv.client() as c:
        a = make_keyed(c, astronaut_bundle, op)
        assert status(c.post("/api/expressions", json=body, headers=a["auth"])) == (
            401,
            "api_key_required",
        )
        assert status(c.post("/api/expressions", json=body, headers=op)) == (
            401,
            "owner_token_required",
        )
        assert status(c.post("/api/expressions", json=body, headers={**op, **PROBE})) == (
            401,
            "bad_owner_token",
        )
        r = c.post("/api/expressions", json=body, headers={**op, **a["auth"]})
        assert r.status_code == 201, r.text
        for headers in (None, PROBE, {"X-API-Key": "SCHEMATHESIS-INVALID-VALUE"}):
            r = c.delete("/api/expressions/never-was", headers=headers)
            assert r.status_code == 401, r.text
        assert status(c.delete("/api/expressions/never-was", headers=op)) == (404, "not_found")
        assert c.delete("/api/expressions/both-needed", headers=op).status_code == 200


def make_keyed(c: httpx.Client, bundle: dict[str, bytes], key: dict[str, str]) -> dict[str, Any]:
    r = c.post("/api/avatars/bundle", files=bundle_files(bundle), headers=key)
    assert r.status_code == 201, r.text
    body = dict(r.json())
    body["auth"] = {"Authorization": f"Bearer {body['owner_token']}"}
    return body
