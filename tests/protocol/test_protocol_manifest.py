"""Protocol v5: a Roster's or RosterUpdate's member names its asset manifest instead of
carrying its assets (SPEC.md 6, "Asset manifests"), checked against
protocol/vectors/control_v5.json (the JS decoder reads the same file); the manifest's bytes
and URL follow from the assets alone; v5's binary messages are exactly v4's."""

from __future__ import annotations

import hashlib
import json
from typing import Any

import pytest
import vector_checks

from mien_protocol.codec import PROTOCOL_VERSION, SUPPORTED_VERSIONS, decode_control, encode_control
from mien_protocol.data import vectors_dir
from mien_protocol.errors import CloseCode, RemoteProtocolError
from mien_protocol.manifest import manifest_bytes, manifest_url, parse_manifest
from mien_protocol.messages import MANIFEST_VERSION, Member, Roster, RosterUpdate

VECTORS: dict[str, Any] = json.loads((vectors_dir() / "control_v5.json").read_text("ascii"))
ASSETS: dict[str, str] = VECTORS["manifest"]["assets"]


def test_version_5_is_spoken_by_default_beside_1_to_4() -> None:
    assert PROTOCOL_VERSION == MANIFEST_VERSION == VECTORS["version"] == 5
    assert SUPPORTED_VERSIONS == (1, 2, 3, 4, 5)


def test_the_manifest_is_the_canonical_json_of_the_sorted_map() -> None:
    pinned = VECTORS["manifest"]
    data = manifest_bytes(ASSETS)
    assert data.decode("ascii") == pinned["bytes"]
    assert json.loads(data) == ASSETS and list(json.loads(data)) == sorted(ASSETS)
    assert manifest_url(ASSETS) == pinned["url"] == "/assets/" + hashlib.sha256(data).hexdigest()
    # the same from pairs in any order (a Roster's member holds sorted pairs)
    assert manifest_url(tuple(reversed(sorted(ASSETS.items())))) == pinned["url"]
    assert manifest_url({}) == pinned["empty_url"]
    # one changed asset: another URL
    changed = {**ASSETS, "closed.png": "/assets/" + "0" * 64}
    assert manifest_url(changed) != pinned["url"]


@pytest.mark.parametrize("v", VECTORS["valid"], ids=lambda v: v["name"])
def test_valid_v5_member_lists_decode(v: dict[str, Any]) -> None:
    msg = decode_control(v["text"])
    assert isinstance(msg, Roster | RosterUpdate) and msg.version == 5
    assert [(m.slot, m.avatar_id, m.manifest) for m in msg.members] == [
        tuple(x) for x in v["members"]
    ]
    assert all(m.assets == () for m in msg.members)
    assert decode_control(encode_control(msg)) == msg


def test_the_encoding_is_the_vectors_text() -> None:
    for v in VECTORS["valid"][:2]:
        assert encode_control(decode_control(v["text"])) == v["text"]


def test_a_v5_member_with_assets_is_written_as_their_manifest() -> None:
    member = Member(0, "alice", tuple(sorted(ASSETS.items())))
    v5 = json.loads(encode_control(Roster(5, "lobby", (member,), (0,), "lib")))
    assert v5["members"] == [{"slot": 0, "avatar_id": "alice", "manifest": manifest_url(ASSETS)}]
    # the same member to a v4 connection: its assets inline, as before
    v4 = json.loads(encode_control(Roster(4, "lobby", (member,), (0,), "lib")))
    assert v4["members"] == [{"slot": 0, "avatar_id": "alice", "assets": ASSETS}]
    update = json.loads(encode_control(RosterUpdate(5, "lobby", (member,), (2,), "lib")))
    assert update["members"][0]["manifest"] == manifest_url(ASSETS)


@pytest.mark.parametrize("v", VECTORS["invalid"], ids=lambda v: v["name"])
def test_invalid_v5_members_are_refused_naming_the_problem(v: dict[str, Any]) -> None:
    with pytest.raises(RemoteProtocolError) as e:
        decode_control(v["text"])
    assert v["error"] in e.value.message
    assert e.value.code == CloseCode.PROTOCOL_ERROR


def test_a_v4_roster_still_needs_its_inline_assets() -> None:
    text = VECTORS["valid"][0]["text"].replace('"version":5', '"version":4')
    with pytest.raises(RemoteProtocolError, match=r"members\[0\]: missing field 'assets'"):
        decode_control(text)


def test_a_fetched_manifest_is_checked_against_its_url() -> None:
    data = manifest_bytes(ASSETS)
    url = manifest_url(ASSETS)
    assert parse_manifest(data, url) == ASSETS
    assert parse_manifest(data) == ASSETS
    other = manifest_url({})
    with pytest.raises(RemoteProtocolError, match="hash to"):
        parse_manifest(data, other)
    with pytest.raises(RemoteProtocolError, match="not valid JSON"):
        parse_manifest(b"{not json")
    with pytest.raises(RemoteProtocolError, match="must map"):
        parse_manifest(b'["/assets/x"]')
    with pytest.raises(RemoteProtocolError, match="must map"):
        parse_manifest(b'{"texture.png": 5}')
    with pytest.raises(RemoteProtocolError, match="not an /assets/<sha256> URL"):
        parse_manifest(data, "/assets/sha256-" + "a" * 64)


VALID_V4 = vector_checks.load("codec_v4_valid.json", 4)
INVALID_V4 = vector_checks.load("codec_v4_invalid.json", 4)


@pytest.mark.parametrize("vector", VALID_V4, ids=vector_checks.ids(VALID_V4))
def test_every_valid_v4_binary_vector_holds_in_v5(vector: dict[str, Any]) -> None:
    vector_checks.check_valid(vector, 5)


@pytest.mark.parametrize("vector", INVALID_V4, ids=vector_checks.ids(INVALID_V4))
def test_every_invalid_v4_binary_vector_fails_alike_in_v5(vector: dict[str, Any]) -> None:
    vector_checks.check_invalid(vector, 5)
