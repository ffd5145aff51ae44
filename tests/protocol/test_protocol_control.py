"""The JSON control messages: round trips, and the errors a malformed one gets."""

from __future__ import annotations

import json
import re

import pytest

from mien_protocol.codec import PROTOCOL_VERSION, decode_control, encode_control
from mien_protocol.control import MAX_CONTROL_SIZE
from mien_protocol.errors import CloseCode, LocalProtocolError, RemoteProtocolError
from mien_protocol.messages import (
    Claim,
    ControlMessage,
    ErrorMessage,
    Hello,
    Member,
    Roster,
    RosterUpdate,
)

ROSTER = Roster(
    version=4,  # v1-v4 carry each member's assets; v5's manifests: test_protocol_manifest.py
    room="lobby",
    members=(
        Member(
            0, "alice", (("eyes_closed", "/assets/sha256-bb"), ("texture", "/assets/sha256-aa"))
        ),
        Member(3, "bob", ()),
    ),
    driven=(3,),
    expression_library="sha256-1234",
)
MESSAGES: list[ControlMessage] = [
    Hello(PROTOCOL_VERSION, "room-token", (Claim("bob", "owner-secret"),)),
    Hello(PROTOCOL_VERSION, "room-token"),
    ROSTER,
    ErrorMessage(int(CloseCode.ROOM_FULL), CloseCode.ROOM_FULL.reason),
]


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: type(m).__name__)
def test_control_messages_round_trip(msg: ControlMessage) -> None:
    assert decode_control(encode_control(msg)) == msg


def test_hello_json_shape_is_the_documented_one() -> None:
    text = encode_control(MESSAGES[0])
    assert json.loads(text) == {
        "type": "hello",
        "version": PROTOCOL_VERSION,
        "token": "room-token",
        "claims": [{"avatar_id": "bob", "owner_token": "owner-secret"}],
    }


def test_unknown_keys_are_ignored_for_forward_compatibility() -> None:
    obj = json.loads(encode_control(ROSTER))
    obj["later_feature"] = {"x": 1}
    assert decode_control(json.dumps(obj)) == ROSTER


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "not a JSON object"),
        ('{"version": 1}', "has no 'type'"),
        ('{"type": "bogus"}', "unknown control message type 'bogus'"),
        ('{"type": "hello", "version": 1, "claims": []}', "hello: missing field 'token'"),
        ('{"type": "hello", "version": "1", "token": "t", "claims": []}', "'version' must be"),
        ('{"type": "hello", "version": true, "token": "t", "claims": []}', "'version' must be"),
        ('{"type": "hello", "version": 1, "token": "t", "claims": {}}', "'claims' must be a list"),
        (
            '{"type": "hello", "version": 1, "token": "t", "claims": [{"avatar_id": "a"}]}',
            "hello.claims[0]: missing field 'owner_token'",
        ),
        (
            '{"type": "roster", "version": 1, "room": "r", "driven": [], "expression_library": "",'
            ' "members": [{"slot": 5000, "avatar_id": "a", "assets": {}}]}',
            "roster.members[0]: field 'slot' must be an integer in 0..4095",
        ),
        (
            '{"type": "roster", "version": 1, "room": "r", "driven": [4], "expression_library": "",'
            ' "members": [{"slot": 1, "avatar_id": "a b", "assets": {}}]}',
            "'avatar_id' must be printable ASCII",
        ),
        (
            '{"type": "roster", "version": 1, "room": "r", "driven": [4], "expression_library": "",'
            ' "members": []}',
            "driven slot 4 is not a member's slot",
        ),
        ('{"type": "error", "code": 99, "reason": "x"}', "'code' must be an integer in 1000..4999"),
    ],
)
def test_malformed_control_messages_name_the_problem(text: str, fragment: str) -> None:
    with pytest.raises(RemoteProtocolError) as info:
        decode_control(text)
    assert fragment in info.value.message
    assert info.value.code == CloseCode.PROTOCOL_ERROR


def test_oversized_control_message_is_too_big() -> None:
    with pytest.raises(RemoteProtocolError) as info:
        decode_control('{"type": "error", "code": 4400, "reason": "' + "x" * 70_000 + '"}')
    assert info.value.code == CloseCode.MESSAGE_TOO_BIG
    assert int(CloseCode.MESSAGE_TOO_BIG) == 1009


def test_encoding_an_invalid_control_message_is_a_local_error() -> None:
    with pytest.raises(LocalProtocolError, match="avatar_id"):
        encode_control(Roster(1, "r", (Member(0, "has space"),)))


def test_every_close_code_has_a_short_ascii_reason() -> None:
    for code in CloseCode:
        assert code.reason and len(code.reason.encode("ascii")) <= 123
    assert int(CloseCode.POLICY_VIOLATION) == 1008
    assert int(CloseCode.VERSION_UNSUPPORTED) == 4426


UPDATE = RosterUpdate(
    3, "lobby", (Member(7, "zoe", (("texture", "/assets/sha256-cc"),)),), (1, 3), "sha256-1234"
)


def test_roster_update_round_trips_in_its_documented_shape() -> None:
    text = encode_control(UPDATE)
    assert decode_control(text) == UPDATE
    assert json.loads(text) == {
        "type": "roster_update",
        "version": 3,
        "room": "lobby",
        "members": [{"slot": 7, "avatar_id": "zoe", "assets": {"texture": "/assets/sha256-cc"}}],
        "left": [1, 3],
        "expression_library": "sha256-1234",
    }


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"left": [3, 1]}, "left slots not ascending: 1 after 3"),
        ({"left": [7]}, "left slot 7 is also in members"),
        ({"left": ["x"]}, "left slot 'x' is not a slot"),
        ({"left": [4096]}, "left slot 4096 is not a slot"),
        ({"members": [{"slot": 1, "avatar_id": "a", "assets": {}}] * 2}, "slot 1 listed twice"),
        ({"members": [{"slot": 1, "avatar_id": "a", "assets": {"t": 5}}]}, ".members[0]: field"),
    ],
)
def test_bad_roster_updates_name_the_problem(change: dict[str, object], fragment: str) -> None:
    obj = json.loads(encode_control(UPDATE)) | change
    with pytest.raises(RemoteProtocolError, match=re.escape(fragment)):
        decode_control(json.dumps(obj))


def test_a_roster_update_may_be_as_big_as_a_roster() -> None:
    members = tuple(Member(s, f"avatar-{s}", (("texture", "/a/" + "x" * 200),)) for s in range(400))
    text = encode_control(RosterUpdate(3, "big", members))
    assert len(text) > MAX_CONTROL_SIZE and decode_control(text) == RosterUpdate(3, "big", members)
