"""Hypothesis strategies for the protocol's messages, shared by the protocol tests."""

from __future__ import annotations

from hypothesis import strategies as st

from mien_protocol.messages import (
    MAX_SLOTS,
    AvatarEntry,
    BinaryMessage,
    Fields,
    Join,
    Ping,
    Pong,
    RoomFrame,
    Snapshot,
    SnapshotRequest,
    StateUpdate,
)

# Slightly past each range, to exercise clamping.
unit = st.floats(-0.2, 1.2, allow_nan=False)
signed = st.floats(-1.2, 1.2, allow_nan=False)
angle = st.floats(-200.0, 200.0, allow_nan=False)
slots = st.integers(0, MAX_SLOTS - 1)
avatar_ids = st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E), min_size=1, max_size=64)

expressions = st.dictionaries(st.integers(0, 255), unit, max_size=12).map(
    lambda d: tuple(d.items())
)
fields = st.builds(
    Fields,
    expressions=st.none() | expressions,
    eyes=st.none() | st.tuples(unit, unit),
    gaze=st.none() | st.tuples(signed, signed),
    gaze_speed=st.none() | st.floats(-1.0, 70.0, allow_nan=False),
    head=st.none() | st.tuples(angle, angle, angle),
    wrinkle=st.none() | unit,
).filter(lambda f: not f.is_empty())


def _entries(draw: st.DrawFn, max_size: int = 12) -> tuple[AvatarEntry, ...]:
    chosen = draw(st.lists(slots, unique=True, max_size=max_size))
    return tuple(AvatarEntry(s, draw(fields)) for s in chosen)


@st.composite
def room_frames(draw: st.DrawFn) -> RoomFrame:
    updates = _entries(draw, max_size=draw(st.sampled_from([4, 70])))
    updated = {e.slot for e in updates}
    joins = tuple(Join(s, draw(avatar_ids)) for s in draw(st.lists(slots, unique=True, max_size=3)))
    joined = {j.slot for j in joins}
    free = [s for s in range(MAX_SLOTS) if s not in updated or s in joined]
    leaves = tuple(draw(st.lists(st.sampled_from(free), unique=True, max_size=3)))
    return RoomFrame(
        draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 2**16 - 1)), updates, joins, leaves
    )


@st.composite
def snapshots(draw: st.DrawFn) -> Snapshot:
    members = tuple(
        Join(s, draw(avatar_ids)) for s in draw(st.lists(slots, unique=True, max_size=6))
    )
    entries = tuple(AvatarEntry(j.slot, draw(fields)) for j in members if draw(st.booleans()))
    return Snapshot(
        draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 2**16 - 1)), entries, members
    )


nonces = st.integers(0, 2**32 - 1)
binary_messages: st.SearchStrategy[BinaryMessage] = st.one_of(
    st.builds(StateUpdate, slots, fields),
    st.just(SnapshotRequest()),
    st.builds(Ping, nonces),
    st.builds(Pong, nonces),
    room_frames(),
    snapshots(),
)
