"""Protocol v4's mouth field and escaped field masks (SPEC.md 4.1, 4.4): the golden vectors
both ways, by every strict prefix and with trailing data; v4's promise to v3 (every v3
vector keeps its bytes and its meaning, so a frame without a mouth is the same bytes for
both); an older receiver never sees the mouth; the server's blocks carry it, give it to
v4 members as deltas and drop it for older ones."""

from __future__ import annotations

import json
from typing import Any

import pytest
import vector_checks

from mien_protocol import blocks, vectors
from mien_protocol.codec import PROTOCOL_VERSION, SUPPORTED_VERSIONS, decode, encode
from mien_protocol.data import vectors_dir
from mien_protocol.errors import LocalProtocolError, RemoteProtocolError
from mien_protocol.messages import (
    DEFAULT_FIELDS,
    AvatarEntry,
    Delta,
    Fields,
    Join,
    RoomFrame,
    Snapshot,
    StateUpdate,
)
from mien_protocol.quant import apply_delta, delta_of, quantise, quantise_fields

V = 4

VALID = vector_checks.load("codec_v4_valid.json", V)
INVALID = vector_checks.load("codec_v4_invalid.json", V)
_ids = vector_checks.ids


def test_version_4_is_still_spoken_beside_1_to_3() -> None:
    # v5 (the default since) changes only the Roster's members: test_protocol_manifest.py
    assert PROTOCOL_VERSION > V and SUPPORTED_VERSIONS[:4] == (1, 2, 3, 4)


@pytest.mark.parametrize("vector", VALID, ids=_ids(VALID))
def test_valid_vector_round_trips_both_ways(vector: dict[str, Any]) -> None:
    vector_checks.check_valid(vector, V)


@pytest.mark.parametrize("vector", INVALID, ids=_ids(INVALID))
def test_invalid_vector_fails_with_its_code_and_message(vector: dict[str, Any]) -> None:
    vector_checks.check_invalid(vector, V)


def _v3_vectors() -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for name in ("codec_v2_valid.json", "codec_v3_valid.json"):  # v2 holds v1's (v2 test)
        out += json.loads((vectors_dir() / name).read_text(encoding="ascii"))["vectors"]
    return out


@pytest.mark.parametrize("vector", _v3_vectors(), ids=_ids(_v3_vectors()))
def test_v3_messages_keep_their_bytes_and_meaning_in_v4(vector: dict[str, Any]) -> None:
    msg = vectors.message_from_json(vector["message"])
    assert encode(msg, V).hex() == vector["hex"]
    assert decode(bytes.fromhex(vector["hex"]), V) == msg


def test_the_mouth_is_left_out_for_older_receivers() -> None:
    f = Fields(gaze=(0.5, 0.0), mouth=0.6)
    assert decode(encode(StateUpdate(1, f), 3), 3) == StateUpdate(1, quantise_fields(f, 3))
    assert quantise_fields(f, 3).mouth is None and quantise_fields(f).mouth == 9 / 15
    with pytest.raises(LocalProtocolError, match="no fields \\(in protocol v3\\)"):
        encode(StateUpdate(1, Fields(mouth=0.5)), 3)
    # a v3 reader sees the escape byte as the empty mask it is in v3
    with pytest.raises(RemoteProtocolError, match="empty field mask"):
        decode(encode(StateUpdate(1, Fields(mouth=0.5))), 3)


def test_mouth_deltas_are_absolute_codes() -> None:
    base = DEFAULT_FIELDS.merge(Fields(mouth=0.2))
    new = Fields(mouth=1.0, gaze=(1 / 127, 0.0))
    d = delta_of(base, new)
    assert d == Delta(gaze=(1, 0), mouth=15)  # 3 -> 15 in one nibble: no step limit
    assert apply_delta(base, d) == quantise_fields(new)


def test_blocks_carry_the_mouth_and_drop_it_for_older_members() -> None:
    full = DEFAULT_FIELDS.merge(Fields(gaze=(0.5, 0.5), mouth=0.4))
    block = blocks.block_of(full)
    assert block[0] == 0x00  # an escaped mask
    assert blocks.fields_of(block) == quantise_fields(full)
    members = (Join(0, "a"),)
    for version in (1, 2, 3, 4):
        snap = blocks.encode_snapshot_blocks(3, 4, members, [(0, block)], version)
        assert snap == encode(Snapshot(3, 4, (AvatarEntry(0, full),), members), version)
    mouth_only = blocks.block_of(Fields(mouth=0.4))
    assert blocks.for_version(mouth_only, 3) is None
    frame = blocks.encode_room_frame_blocks(1, 2, [(0, mouth_only), (1, block)], b"", 3)
    assert decode(frame, 3) == quantise(RoomFrame(1, 2, (AvatarEntry(1, full),)), 3)
    # merged state keeps the mouth; a v4 delta of a mouth change is one nibble
    merged = blocks.merge(block, blocks.block_of(Fields(gaze=(0.0, 0.0))))
    assert blocks.fields_of(merged).mouth == 6 / 15
    state = blocks.parts(block)
    d = blocks.delta_block(state, blocks.block_of(Fields(mouth=1.0)))
    assert d is not None and d.hex() == "0080030f"
    v4 = decode(blocks.encode_room_frame_blocks(1, 2, [(0, d)], b"", V), V)
    assert isinstance(v4, RoomFrame) and v4.updates[0].fields == Delta(mouth=15)


def test_parse_state_update_takes_a_mouth() -> None:
    msg = StateUpdate(2, Fields(eyes=(0.0, 1.0), mouth=0.5))
    slot, block = blocks.parse_state_update(encode(msg), V)
    assert slot == 2 and blocks.fields_of(block) == quantise_fields(msg.fields)
    with pytest.raises(RemoteProtocolError, match="empty field mask"):
        blocks.parse_state_update(encode(msg), 3)
