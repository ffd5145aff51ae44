"""Delta frames (protocol v3, SPEC.md 4.4) through the room state machine: a v3 member
applying the delta frames, a v2 member applying the absolute ones and a member that
joins late from a Snapshot hold exactly the room's state after every frame, whatever the
avatars do; and the delta frame is the smaller one for a tracked face."""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from mien_client.view import Outcome, RoomView
from mien_protocol.codec import decode, decode_control
from mien_protocol.messages import Fields, RoomFrame, RosterUpdate, Snapshot
from mien_server.room import Room

_code = st.integers(-3, 3)


@st.composite
def moves(draw: st.DrawFn) -> list[dict[int, Fields]]:
    """Per frame, per avatar slot 0..3: the fields it sends (small steps, sometimes jumps,
    blinks and expression changes)."""
    out: list[dict[int, Fields]] = []
    pos = {s: [0, 0, 0, 0, 0, 100] for s in range(4)}  # gx, gy, yaw, pitch, roll, weight
    for _ in range(draw(st.integers(1, 25))):
        frame: dict[int, Fields] = {}
        for s in draw(st.sets(st.integers(0, 3), min_size=1)):
            p = pos[s]
            jump = draw(st.integers(0, 9)) == 0
            for i in range(5):
                step = draw(st.integers(-60, 60)) if jump else draw(_code)
                p[i] = max(-127, min(127, p[i] + step))
            p[5] = max(1, min(255, p[5] + draw(_code)))
            eid = draw(st.sampled_from([4, 4, 4, 2]))
            frame[s] = Fields(
                expressions=((eid, p[5] / 255),) if draw(st.booleans()) else None,
                eyes=(draw(st.sampled_from([0, 0, 15])) / 15, 0.0) if draw(st.booleans()) else None,
                gaze=(p[0] / 127, p[1] / 127),
                head=(float(p[2]), float(p[3]), float(p[4])) if draw(st.booleans()) else None,
                wrinkle=draw(st.integers(0, 255)) / 255 if draw(st.booleans()) else None,
            )
        out.append(frame)
    return out


def _feed(view: RoomView, data: bytes, version: int) -> None:
    msg = decode(data, version)
    if isinstance(msg, Snapshot):
        view.receive_snapshot(msg)
    else:
        assert isinstance(msg, RoomFrame)
        assert view.receive_frame(msg) is Outcome.APPLIED


@settings(max_examples=150, deadline=None)
@given(moves(), st.integers(0, 24))
def test_v3_v2_and_late_members_hold_the_room_state(
    plan: list[dict[int, Fields]], late: int
) -> None:
    room = Room("r", 1)
    room.join("driver", [(f"a{s}", ()) for s in range(4)], version=3)
    room.join("v2", [], version=2)
    views = {"driver": (RoomView(), 3), "v2": (RoomView(), 2)}

    def deliver(flush: object) -> None:
        for key, (view, version) in views.items():
            for payload in room.deliver(key, flush, True):  # type: ignore[arg-type]
                if isinstance(payload, bytes):
                    _feed(view, payload, version)

    deliver(room.flush())
    for i, updates in enumerate(plan):
        if i == late:
            room.join("late", [], version=3)
            views["late"] = (RoomView(), 3)
        for s, f in updates.items():
            room.update("driver", s, f)
        deliver(room.flush())
        for key, (view, _) in views.items():
            for s in range(4):
                assert view.targets[s] == room.state_of(s), (key, i, s)


def test_a_tracked_face_costs_fewer_bytes_in_delta_frames() -> None:
    room = Room("r", 1)
    room.join("d", [(f"a{s}", ()) for s in range(10)], version=3)
    room.join("old", [], version=2)
    room.flush()
    sizes = []
    for t in range(30):
        for s in range(10):
            g = (t % 5 + s) / 127  # steps of 1, and -4 every fifth frame
            room.update(
                "d",
                s,
                Fields(
                    expressions=((4, (100 + t) / 255), (2, (50 + s) / 255)),
                    eyes=(0.0, 0.0),
                    gaze=(g, -g),
                    head=(float(t % 5), 1.0, -1.0),
                    wrinkle=t / 255,
                ),
            )
        f = room.flush()
        assert f is not None
        sizes.append((len(f.frame), len(f.frame_v3)))
    v2, v3 = sizes[-1]
    # every field of ten avatars: 13 bytes an entry absolute (12 with the repeat flag),
    # 7 as deltas (6): slot, mask, 10 nibbles (SPEC.md 8)
    assert (v2, v3) == (4 + 13 + 12 * 9, 4 + 7 + 6 * 9)


def test_v3_members_get_roster_updates_v2_members_whole_rosters() -> None:
    room = Room("r", 1, presence_interval=0.0)
    assets = (("texture", "/assets/sha256-t"),)
    room.join("new3", [("a", assets)], version=3)
    room.join("old2", [("b", assets)], version=2)
    f = room.flush(now=1.0)
    first = {k: room.deliver(k, f, True) for k in ("new3", "old2")}
    assert all(json.loads(str(p[0]))["type"] == "roster" for p in first.values())
    room.join("late", [("c", assets)], version=3)
    room.leave("old2")
    f = room.flush(now=2.0)
    assert f is not None and (f.joins, f.leaves) == (1, 1)
    update, frame = room.deliver("new3", f, True)
    msg = decode_control(str(update))
    assert isinstance(msg, RosterUpdate)
    assert [(m.slot, m.avatar_id, m.assets) for m in msg.members] == [(2, "c", assets)]
    assert msg.left == (1,) and frame == f.frame_v3
    # the newcomer has no Roster yet: a whole one (with its driven slot)
    roster, _ = room.deliver("late", f, True)
    assert json.loads(str(roster))["type"] == "roster" and '"driven":[2]' in str(roster)
    # a v3 member that held no Roster as new as the update's base gets a whole one
    room.join("x", [("d", assets)], version=3)
    f = room.flush(now=3.0)
    room.members["late"].roster_seen = -1
    assert json.loads(str(room.deliver("late", f, True)[0]))["type"] == "roster"


def test_a_join_in_a_big_room_costs_a_small_update() -> None:
    room = Room("r", 1, presence_interval=0.0, max_members=1000)
    assets = (("texture", "/assets/sha256-" + "t" * 64), ("uv", "/assets/sha256-" + "u" * 64))
    for i in range(300):
        room.join(f"m{i}", [(f"avatar-{i}", assets)], version=3)
    f = room.flush(now=1.0)
    whole = [room.deliver(f"m{i}", f, True)[0] for i in range(300)]
    room.join("one-more", [("avatar-x", assets)], version=3)
    f = room.flush(now=100.0)
    update = room.deliver("m0", f, True)[0]
    assert len(str(update)) * 100 < len(str(whole[0]))  # 300 avatars' URLs vs one's
