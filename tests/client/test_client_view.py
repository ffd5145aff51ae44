"""The sans-I/O halves of the client: RoomView applies frames in (epoch, seq) order,
reports a gap once and drops frames until the Snapshot, and Outbox sends only what
changed as the wire carries it."""

from __future__ import annotations

from mien_client.view import Outbox, Outcome, RoomView
from mien_protocol.messages import (
    DEFAULT_FIELDS,
    AvatarEntry,
    Fields,
    Join,
    RoomFrame,
    Roster,
    Snapshot,
)


def joined_view() -> RoomView:
    v = RoomView()
    v.receive_roster(Roster(1, "r", (), (), "lib"))
    v.receive_snapshot(
        Snapshot(
            3, 10, (AvatarEntry(0, DEFAULT_FIELDS.merge(Fields(gaze=(0.5, 0.0)))),), (Join(0, "a"),)
        )
    )
    return v


def test_frames_apply_in_order_leaves_joins_updates() -> None:
    v = joined_view()
    assert v.synced and v.members == {0: "a"} and v.targets[0].gaze == (0.5, 0.0)
    f = RoomFrame(3, 11, (AvatarEntry(1, Fields(eyes=(1.0, 1.0))),), (Join(1, "b"),), (0,))
    assert v.receive_frame(f) is Outcome.APPLIED
    assert v.members == {1: "b"} and v.targets[1].eyes == (1.0, 1.0)
    assert v.targets[1].gaze == (0.0, 0.0)  # the rest at defaults
    assert v.take_changed() == {0, 1} and v.take_changed() == set()


def test_a_gap_is_reported_once_then_frames_wait_for_the_snapshot() -> None:
    v = joined_view()
    assert v.receive_frame(RoomFrame(3, 12)) is Outcome.GAP  # 11 went missing
    assert (
        v.receive_frame(RoomFrame(3, 13, (AvatarEntry(0, Fields(gaze=(0.0, 1.0))),)))
        is Outcome.DROPPED
    )
    assert v.targets[0].gaze == (0.5, 0.0) and v.gaps == 1
    v.receive_snapshot(
        Snapshot(
            3, 13, (AvatarEntry(0, DEFAULT_FIELDS.merge(Fields(gaze=(0.0, 1.0)))),), (Join(0, "a"),)
        )
    )
    assert v.targets[0].gaze == (0.0, 1.0)
    assert v.receive_frame(RoomFrame(3, 14)) is Outcome.APPLIED


def test_a_new_epoch_is_a_gap_and_seq_wraps() -> None:
    v = joined_view()
    assert v.receive_frame(RoomFrame(4, 11)) is Outcome.GAP
    v.receive_snapshot(Snapshot(4, 65535, (), (Join(0, "a"),)))
    assert v.receive_frame(RoomFrame(4, 0)) is Outcome.APPLIED


def test_outbox_sends_only_changes_the_wire_can_see() -> None:
    box = Outbox()
    first = box.diff(Fields(gaze=(0.5, 0.0), eyes=(0.0, 0.0)))
    assert first.gaze == (64 / 127, 0.0) and first.eyes is None  # eyes open is the default
    assert box.diff(Fields(gaze=(0.501, 0.0))).is_empty()  # same wire code
    assert box.diff(Fields(gaze=(0.6, 0.0), head=(10.0, 0.0, 0.0))) == Fields(
        gaze=(76 / 127, 0.0), head=(10.0, 0.0, 0.0)
    )
    box.reset()
    assert box.diff(Fields(gaze=(0.6, 0.0))).gaze is not None
