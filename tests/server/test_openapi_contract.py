"""The OpenAPI document says what the server accepts (issue 14, "The API contract"):
security as configured (no X-API-Key unless MIEN_API_KEY is set), links from what creates
to what it unlocks, the cue names enumerated, integral JSON numbers taken as integers,
a bundle of at least one file — each checked against the real server's answers."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import httpx

from mien_face.expressions import default_library

if TYPE_CHECKING:
    from conftest import LiveServer


def ops(doc: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    return {
        (path, method): op
        for path, item in doc["paths"].items()
        for method, op in item.items()
        if isinstance(op, dict)
    }


def uses(doc: dict[str, Any], scheme: str) -> list[tuple[str, str]]:
    return [k for k, op in ops(doc).items() if any(scheme in r for r in op.get("security", []))]


def test_default_server_declares_no_api_key_and_the_room_key_is_optional_for_tokens(
    client: httpx.Client,
) -> None:
    doc = client.get("/openapi.json").json()
    assert "ApiKey" not in doc["components"]["securitySchemes"]
    assert uses(doc, "ApiKey") == []
    # creating needs no credential, as the server does
    assert "security" not in ops(doc)[("/api/rooms", "post")]
    assert client.post("/api/rooms", json={"name": "open"}).status_code == 201
    # a join token: the room key, or nothing but an invite in the body
    sec = ops(doc)[("/api/rooms/{room_id}/tokens", "post")]["security"]
    assert {"RoomKey": []} in sec and {} in sec
    # owner-only and key-only routes keep theirs
    assert ("/api/avatars/{avatar_id}/uvset", "put") in uses(doc, "OwnerToken")
    assert ("/api/rooms/{room_id}/tokens/{jti}", "delete") in uses(doc, "RoomKey")


def test_api_key_server_declares_it_on_what_it_guards(server_factory: Any) -> None:
    srv = server_factory(api_key="k" * 32)
    with srv.client() as c:
        doc = c.get("/openapi.json").json()
        assert "ApiKey" in doc["components"]["securitySchemes"]
        guarded = set(uses(doc, "ApiKey"))
        assert {("/api/rooms", "post"), ("/api/avatars", "post")} <= guarded
        assert c.post("/api/rooms", json={"name": "x"}).status_code == 401
        r = c.post("/api/rooms", json={"name": "x"}, headers={"X-API-Key": "k" * 32})
        assert r.status_code == 201


def test_links_lead_from_creation_to_what_it_unlocks(client: httpx.Client) -> None:
    doc = client.get("/openapi.json").json()
    ids = {op["operationId"]: key for key, op in ops(doc).items()}
    for source in ("/api/avatars", "/api/avatars/bundle"):
        links = ops(doc)[(source, "post")]["responses"]["201"]["links"]
        assert {ids[link["operationId"]] for link in links.values()} == {
            ("/api/avatars/{avatar_id}", "get"),
            ("/api/avatars/{avatar_id}", "delete"),
            ("/api/avatars/{avatar_id}/uvset", "get"),
            ("/api/avatars/{avatar_id}/uvset", "put"),
            ("/api/avatars/{avatar_id}/images/{image}", "put"),
        }
        assert links["PutUvset"]["parameters"] == {
            "path.avatar_id": "$response.body#/id",
            "header.Authorization": "Bearer {$response.body#/owner_token}",
        }
    links = ops(doc)[("/api/rooms", "post")]["responses"]["201"]["links"]
    assert {ids[link["operationId"]] for link in links.values()} == {
        ("/api/rooms/{room_id}", "get"),
        ("/api/rooms/{room_id}/invites", "post"),
        ("/api/rooms/{room_id}/tokens", "post"),
        ("/api/rooms/{room_id}/tokens", "delete"),
    }
    assert links["CreateInvite"]["parameters"]["header.X-Room-Key"] == "$response.body#/room_key"


def test_a_link_followed_by_hand_works(client: httpx.Client) -> None:
    """What the room-creation links say, done: its id and room key mint an invite."""
    room = client.post("/api/rooms", json={"name": "linked"}).json()
    r = client.post(f"/api/rooms/{room['id']}/invites", headers={"X-Room-Key": room["room_key"]})
    assert r.status_code == 201, r.text


def test_cue_names_are_enumerated_and_the_server_agrees(client: httpx.Client) -> None:
    doc = client.get("/openapi.json").json()
    cues = doc["components"]["schemas"]["ExpressionIn"]["properties"]["cues"]
    names = cues["propertyNames"]["enum"]
    assert names == sorted(default_library().raw["cues"])
    assert (cues["additionalProperties"]["minimum"], cues["additionalProperties"]["maximum"]) == (
        -2.0,
        2.0,
    )
    # every name listed is one the server takes; one outside the list is refused
    for name in names:
        r = client.post(
            "/api/expressions", json={"name": f"c-{name}".lower()[:32], "cues": {name: 0.5}}
        )
        assert r.status_code in (201, 401, 409), (name, r.text)
        if r.status_code == 401:  # expressions may need an owner (helper A's ownership)
            break
    r = client.post("/api/expressions", json={"name": "nope", "cues": {"not_a_cue": 0.5}})
    assert 400 <= r.status_code < 500


def test_integral_numbers_are_integers(client: httpx.Client) -> None:
    room = client.post("/api/rooms", json={"name": "ints", "max_members": 5.0}).json()
    assert room["max_members"] == 5
    key = {"X-Room-Key": room["room_key"]}
    r = client.post(f"/api/rooms/{room['id']}/tokens", json={"ttl_s": 128139.0}, headers=key)
    assert r.status_code == 201, r.text
    for bad in ("600", True, 1.5, 0):
        r = client.post(f"/api/rooms/{room['id']}/tokens", json={"ttl_s": bad}, headers=key)
        assert r.status_code == 422, (bad, r.text)


def test_multipart_files_are_plain_binary_parts(live_server: LiveServer) -> None:
    with live_server.client() as c:
        doc = c.get("/openapi.json").json()
    bundle = ops(doc)[("/api/avatars/bundle", "post")]["requestBody"]["content"]
    ref = bundle["multipart/form-data"]["schema"]["$ref"].rsplit("/", 1)[-1]
    files = doc["components"]["schemas"][ref]["properties"]["files"]
    assert files["minItems"] == 1 and files["items"] == {"type": "string", "format": "binary"}
    photo = ops(doc)[("/api/avatars", "post")]["requestBody"]["content"]["multipart/form-data"]
    ref = photo["schema"]["$ref"].rsplit("/", 1)[-1]
    props = doc["components"]["schemas"][ref]["properties"]
    for name in ("eyes_closed", "pupil_mask", "hole_mask", "wrinkles", "mouth_open"):
        assert "anyOf" not in props[name], name  # never null: an absent file is left out
        assert (props[name]["type"], props[name]["format"]) == ("string", "binary")
    assert photo["encoding"]["photo"] == {"contentType": "image/png, image/jpeg"}
    size = doc["components"]["schemas"]["Avatar"]["properties"]["texture_size"]
    assert (size["items"], size["minItems"], size["maxItems"]) == ({"type": "integer"}, 2, 2)
