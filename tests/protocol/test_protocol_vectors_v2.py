"""Protocol v2's golden vectors (varint slots and counts, the entry slot escape), checked
both ways, by every strict prefix and with trailing data; and v2's promise to v1 clients:
every v1 vector without slot 127 or a count of 128 has the same bytes in v2."""

from __future__ import annotations

import json
from typing import Any

import pytest
import vector_checks

from mien_protocol import vectors
from mien_protocol.codec import decode, encode
from mien_protocol.data import vectors_dir
from mien_protocol.errors import LocalProtocolError, RemoteProtocolError
from mien_protocol.messages import MAX_SLOTS_V2, Fields, RoomFrame, Snapshot, StateUpdate

V = 2


VALID = vector_checks.load("codec_v2_valid.json", V)
INVALID = vector_checks.load("codec_v2_invalid.json", V)
_ids = vector_checks.ids


@pytest.mark.parametrize("vector", VALID, ids=_ids(VALID))
def test_valid_vector_round_trips_both_ways(vector: dict[str, Any]) -> None:
    vector_checks.check_valid(vector, V)


@pytest.mark.parametrize("vector", INVALID, ids=_ids(INVALID))
def test_invalid_vector_fails_with_its_code_and_message(vector: dict[str, Any]) -> None:
    vector_checks.check_invalid(vector, V)


def _v1_vectors() -> list[dict[str, Any]]:
    doc = json.loads((vectors_dir() / "codec_valid.json").read_text(encoding="ascii"))
    out: list[dict[str, Any]] = doc["vectors"]
    return out


def _uses_slot_127_or_count_128(msg: object) -> bool:
    if isinstance(msg, StateUpdate):
        return msg.slot == 127
    if isinstance(msg, RoomFrame):
        slots = [e.slot for e in msg.updates]
        return 127 in slots or len(slots) >= 128
    if isinstance(msg, Snapshot):
        return any(e.slot == 127 for e in msg.entries) or len(msg.members) >= 128
    return False


@pytest.mark.parametrize("vector", _v1_vectors(), ids=_ids(_v1_vectors()))
def test_v1_messages_keep_their_bytes_in_v2(vector: dict[str, Any]) -> None:
    msg = vectors.message_from_json(vector["message"])
    if isinstance(msg, RoomFrame) and any(e.slot == 127 for e in msg.updates):
        assert encode(msg, V).hex() != vector["hex"]  # the one place v2 differs
    elif not _uses_slot_127_or_count_128(msg):
        assert encode(msg, V).hex() == vector["hex"]
        assert decode(bytes.fromhex(vector["hex"]), V) == msg


def test_v1_refuses_wide_slots_v2_takes_them() -> None:
    with pytest.raises(LocalProtocolError, match="slot 128"):
        encode(StateUpdate(128, Fields(wrinkle=0.1)), 1)
    assert decode(encode(StateUpdate(MAX_SLOTS_V2 - 1, Fields(wrinkle=0.0)))) == StateUpdate(
        MAX_SLOTS_V2 - 1, Fields(wrinkle=0.0)
    )
    with pytest.raises(LocalProtocolError, match="slot 4096"):
        encode(StateUpdate(MAX_SLOTS_V2, Fields(wrinkle=0.1)))


def test_vector_files_are_what_the_generator_writes() -> None:
    for filename in vectors.FILES:
        on_disk = (vectors_dir() / filename).read_text(encoding="ascii")
        assert on_disk == vectors.render(vectors.document(filename)), f"{filename} is stale"


def test_a_roster_may_pass_64_kib_other_control_messages_may_not() -> None:
    from mien_protocol.codec import decode_control, encode_control
    from mien_protocol.control import MAX_CONTROL_SIZE
    from mien_protocol.messages import ErrorMessage, Member, Roster

    assets = (("texture", "/assets/sha256-" + "a" * 64), ("uv", "/assets/sha256-" + "b" * 64))
    members = tuple(Member(s, f"avatar-{s}", assets) for s in range(600))
    text = encode_control(Roster(V, "big", members))
    assert len(text) > MAX_CONTROL_SIZE and decode_control(text) == Roster(V, "big", members)
    with pytest.raises(RemoteProtocolError, match="exceeds") as info:
        decode_control(text, MAX_CONTROL_SIZE)  # what a server reading a client passes
    assert info.value.code == 1009
    padded = encode_control(ErrorMessage(4003, "full"))[:-1] + ',"pad":"' + "x" * 70000 + '"}'
    with pytest.raises(RemoteProtocolError, match="exceeds"):
        decode_control(padded)
