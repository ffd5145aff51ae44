"""Field blocks (the relay's byte-level path) agree with the codec: a StateUpdate is
accepted by ``parse_state_update`` exactly when ``decode`` accepts it, merging blocks is
``Fields.merge``, and frames and snapshots built from blocks are the codec's bytes."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from protocol_strategies import fields

from mien_protocol import blocks
from mien_protocol.codec import decode, encode, encode_room_frame
from mien_protocol.errors import RemoteProtocolError
from mien_protocol.messages import DEFAULT_FIELDS, AvatarEntry, Fields, Join, Snapshot, StateUpdate
from mien_protocol.quant import quantise

wide_slots = st.integers(0, 4095)


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=0, max_size=16))
def test_parse_accepts_exactly_what_decode_accepts(body: bytes) -> None:
    for data in (
        b"\x02" + body,
        b"\x02\x05" + body,
        b"\x02\x05\x08" + body,
        b"\x02\x85\x01\x08" + body,  # a two-byte slot
        b"\x02\x85\x00\x08" + body,  # a non-canonical one
        b"\x02\xff\x7f\x08" + body,  # beyond 4095
    ):
        try:
            msg = decode(data)
        except RemoteProtocolError as exc:
            try:
                blocks.parse_state_update(data)
            except RemoteProtocolError as exc2:
                assert exc2.message == exc.message
            else:
                raise AssertionError(f"{data.hex()} parsed, decode says {exc.message}")
            continue
        assert isinstance(msg, StateUpdate)
        assert blocks.parse_state_update(data) == (msg.slot, blocks.block_of(msg.fields))


@settings(max_examples=300, deadline=None)
@given(wide_slots, fields)
def test_a_state_updates_block_is_its_fields(slot: int, f: Fields) -> None:
    data = encode(StateUpdate(slot, f))
    got_slot, block = blocks.parse_state_update(data)
    assert got_slot == slot and block == blocks.block_of(f)
    assert blocks.join(blocks.parts(block)) == block


@settings(max_examples=300, deadline=None)
@given(fields, fields)
def test_merge_is_fields_merge(a: Fields, b: Fields) -> None:
    merged = blocks.merge(blocks.block_of(a), blocks.block_of(b))
    assert merged == blocks.block_of(quantise(a).merge(quantise(b)))


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(wide_slots, fields, max_size=40), st.integers(0, 300), st.booleans())
def test_frames_from_blocks_are_the_codecs_bytes(
    updates: dict[int, Fields], epoch: int, with_presence: bool
) -> None:
    entries = [AvatarEntry(s, f) for s, f in sorted(updates.items())]
    joins = (Join(4097 % 4096, "newcomer"),) if with_presence else ()
    leaves = (4000,) if with_presence and 4000 not in updates else ()
    section = blocks.presence_section(joins, leaves) if joins or leaves else b""
    raw = [(e.slot, blocks.block_of(e.fields)) for e in entries]
    assert blocks.encode_room_frame_blocks(epoch, 9, raw, section) == encode_room_frame(
        epoch, 9, entries, joins, leaves
    )


def test_snapshot_from_blocks_is_the_codecs_bytes() -> None:
    members = (Join(0, "a"), Join(130, "b"))
    full = DEFAULT_FIELDS.merge(Fields(gaze=(0.5, 0.5)))
    raw = [(130, blocks.block_of(full))]
    assert blocks.encode_snapshot_blocks(3, 4, members, raw) == encode(
        Snapshot(3, 4, (AvatarEntry(130, full),), members)
    )
    assert blocks.block_of(DEFAULT_FIELDS) == blocks.DEFAULT_BLOCK
