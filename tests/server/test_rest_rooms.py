"""Rooms over REST: create (room key once, invite link), list, get; join tokens minted
with the room key or an invite, naming only avatars whose owner tokens were shown."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import httpx
import pytest
from test_rest_avatars import bundle_files, refused

from mien_server import auth

if TYPE_CHECKING:
    from conftest import LiveServer


@pytest.fixture(scope="module")
def room(live_server: LiveServer) -> dict[str, Any]:
    with live_server.client() as c:
        r = c.post("/api/rooms", json={"name": "standup", "max_members": 12})
    assert r.status_code == 201, r.text
    return dict(r.json())


@pytest.fixture(scope="module")
def avatars(live_server: LiveServer, astronaut_bundle: dict[str, bytes]) -> list[dict[str, Any]]:
    out = []
    with live_server.client() as c:
        for k in range(2):
            r = c.post(
                "/api/avatars/bundle", files=bundle_files(astronaut_bundle), data={"name": f"a{k}"}
            )
            assert r.status_code == 201, r.text
            out.append(r.json())
    return out


def claims(*avs: dict[str, Any]) -> list[dict[str, str]]:
    return [{"id": a["id"], "owner_token": a["owner_token"]} for a in avs]


def test_create_list_get(
    room: dict[str, Any], client: httpx.Client, live_server: LiveServer
) -> None:
    assert room["name"] == "standup" and room["max_members"] == 12
    assert room["room_key"] and room["library_version"]
    assert room["invite_url"] == (
        f"{live_server.url}/#room={room['id']}&invite={room['invite_token']}"
    )
    got = client.get(f"/api/rooms/{room['id']}").json()
    assert "room_key" not in got and got["id"] == room["id"]
    assert room["id"] in [r["id"] for r in client.get("/api/rooms").json()]
    refused(client.get("/api/rooms/nope"), 404, "not_found")


def test_max_members_is_capped(client: httpx.Client, live_server: LiveServer) -> None:
    r = client.post("/api/rooms", json={"name": "default"})
    assert r.json()["max_members"] == live_server.settings.max_members_per_room


@pytest.mark.parametrize(
    "body",
    [
        {},
        {"name": ""},
        {"name": "x" * 65},
        {"name": "r", "max_members": 0},
        {"name": "r", "max_members": 256},
        {"name": "r", "colour": "red"},
        {"name": 5},
    ],
)
def test_bad_room_refused(
    client: httpx.Client, live_server: LiveServer, body: dict[str, Any]
) -> None:
    before = live_server.counts()
    refused(client.post("/api/rooms", json=body), 422, "invalid_request")
    assert live_server.counts() == before


def test_join_token_with_room_key(
    room: dict[str, Any],
    avatars: list[dict[str, Any]],
    client: httpx.Client,
    live_server: LiveServer,
) -> None:
    r = client.post(
        f"/api/rooms/{room['id']}/tokens",
        headers={"X-Room-Key": room["room_key"]},
        json={"avatars": claims(*avatars), "ttl_s": 60},
    )
    assert r.status_code == 201, r.text
    body = r.json()
    c = auth.verify(live_server.settings.secret or "", body["token"], kind="join")
    assert c.room == room["id"] and list(c.avatars) == [a["id"] for a in avatars]
    assert body["avatars"] == list(c.avatars)
    assert abs(body["expires"] - (time.time() + 60)) < 5


def test_join_token_ttl_is_capped(
    room: dict[str, Any], client: httpx.Client, live_server: LiveServer
) -> None:
    r = client.post(
        f"/api/rooms/{room['id']}/tokens",
        headers={"X-Room-Key": room["room_key"]},
        json={"ttl_s": 10**9},
    )
    assert r.json()["expires"] <= time.time() + live_server.settings.join_token_ttl_s + 5


def test_join_token_with_invite(
    room: dict[str, Any], avatars: list[dict[str, Any]], client: httpx.Client
) -> None:
    r = client.post(
        f"/api/rooms/{room['id']}/tokens",
        json={"invite": room["invite_token"], "avatars": claims(avatars[1])},
    )
    assert r.status_code == 201, r.text
    assert r.json()["avatars"] == [avatars[1]["id"]]
    # A spectator: no avatars.
    r = client.post(f"/api/rooms/{room['id']}/tokens", json={"invite": room["invite_token"]})
    assert r.status_code == 201 and r.json()["avatars"] == []


def test_new_invite_needs_room_key(room: dict[str, Any], client: httpx.Client) -> None:
    url = f"/api/rooms/{room['id']}/invites"
    refused(client.post(url), 401, "room_key_required")
    refused(client.post(url, headers={"X-Room-Key": "wrong"}), 403, "bad_room_key")
    r = client.post(url, headers={"X-Room-Key": room["room_key"]})
    assert r.status_code == 201
    inv = r.json()["invite_token"]
    assert client.post(f"/api/rooms/{room['id']}/tokens", json={"invite": inv}).status_code == 201


def test_join_token_refusals(
    room: dict[str, Any],
    avatars: list[dict[str, Any]],
    client: httpx.Client,
    live_server: LiveServer,
) -> None:
    url = f"/api/rooms/{room['id']}/tokens"
    key = {"X-Room-Key": room["room_key"]}
    secret = live_server.settings.secret or ""
    refused(client.post(url, json={}), 401, "room_key_required")
    refused(client.post(url, json={}, headers={"X-Room-Key": "nope"}), 403, "bad_room_key")
    refused(client.post(url, json={"invite": "garbage"}), 403, "invite_bad_token")
    other = auth.sign(secret, "invite", "another-room")
    refused(client.post(url, json={"invite": other}), 403, "invite_wrong_room")
    old = auth.sign(secret, "invite", room["id"], ttl_s=-10)
    refused(client.post(url, json={"invite": old}), 403, "invite_expired")
    join = auth.sign(secret, "join", room["id"])
    refused(client.post(url, json={"invite": join}), 403, "invite_bad_token")
    forged = auth.sign("not-the-secret", "invite", room["id"])
    refused(client.post(url, json={"invite": forged}), 403, "invite_bad_token")
    # Someone else's avatar: its owner token was not presented.
    stolen = [{"id": avatars[0]["id"], "owner_token": avatars[1]["owner_token"]}]
    refused(client.post(url, json={"avatars": stolen}, headers=key), 403, "not_owner")
    # no such avatar: refused as a wrong token is (403), whatever the token's form
    for token in ("x", "A" * 32, avatars[0]["owner_token"]):
        ghost = [{"id": "ghost", "owner_token": token}]
        refused(client.post(url, json={"avatars": ghost}, headers=key), 403, "not_owner")
    refused(client.post("/api/rooms/nope/tokens", json={}, headers=key), 404)
    refused(client.post(url, json={"ttl_s": 0}, headers=key), 422, "invalid_request")


def test_api_key_guards_creation(server_factory: Any, astronaut_bundle: dict[str, bytes]) -> None:
    srv = server_factory(api_key="sesame")
    with srv.client() as c:
        refused(c.post("/api/rooms", json={"name": "r"}), 401, "api_key_required")
        refused(
            c.post("/api/rooms", json={"name": "r"}, headers={"X-API-Key": "no"}),
            403,
            "bad_api_key",
        )
        refused(c.post("/api/avatars/bundle", files=bundle_files(astronaut_bundle)), 401)
        refused(c.post("/api/expressions", json={"name": "x", "cues": {}}), 401)
        assert srv.counts()["rooms"] == srv.counts()["avatars"] == 0
        ok = {"X-API-Key": "sesame"}
        assert c.post("/api/rooms", json={"name": "r"}, headers=ok).status_code == 201
        r = c.post("/api/avatars/bundle", files=bundle_files(astronaut_bundle), headers=ok)
        assert r.status_code == 201
        # Reading stays open.
        assert c.get("/api/rooms").status_code == c.get("/api/avatars").status_code == 200
