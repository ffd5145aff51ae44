"""The expression library over REST: the shipped library, user-defined expressions made
of existing cues (validated, 409 on a duplicate), kept across restarts, and the version
rooms report changing with it."""

from __future__ import annotations

from typing import Any

import httpx
import pytest
from test_rest_avatars import refused

from mien_face.expressions import BUILTIN, default_library


def test_shipped_library(client: httpx.Client) -> None:
    body = client.get("/api/expressions").json()
    assert body["version"] == default_library().version
    assert body["names"] == list(BUILTIN) and body["custom"] == []
    assert body["library"]["name"] == "mien-expressions"


def test_add_expression_and_version_changes(client: httpx.Client) -> None:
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
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["names"][-1] == "smirk" and body["custom"] == ["smirk"]
    assert body["version"] != before
    assert client.get("/api/expressions").json() == body
    assert client.get(f"/api/rooms/{room['id']}").json()["library_version"] == body["version"]
    refused(client.post("/api/expressions", json={"name": "smirk", "cues": {}}), 409, "duplicate")
    refused(client.post("/api/expressions", json={"name": "happy", "cues": {}}), 409, "duplicate")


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
    client: httpx.Client, body: dict[str, Any], code: str, live_server: Any
) -> None:
    before = live_server.counts()
    refused(client.post("/api/expressions", json=body), 422, code)
    assert live_server.counts() == before


def test_custom_expressions_survive_restart(server_factory: Any, tmp_path: Any) -> None:
    data = tmp_path / "lib"
    srv = server_factory(data_dir=data)
    with srv.client() as c:
        assert (
            c.post("/api/expressions", json={"name": "wry", "cues": {"lips_press": 1}}).status_code
            == 201
        )
        version = c.get("/api/expressions").json()["version"]
    srv.stop()
    srv = server_factory(data_dir=data)
    with srv.client() as c:
        body = c.get("/api/expressions").json()
    assert body["custom"] == ["wry"] and body["version"] == version
