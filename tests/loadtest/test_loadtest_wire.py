"""The load-test bots' header-only readers against frames the real room encodes: update
counts, and probe counters read whether a probe's gaze comes absolute or as a v3 delta,
through joins, Snapshots and v2 frames alike."""

from __future__ import annotations

from mien_loadtest.wire import counter_gaze, mien_counts, mien_probe
from mien_protocol.messages import Fields
from mien_server.room import Room


def test_probe_counters_read_through_delta_frames_and_snapshots() -> None:
    room = Room("r", 1)
    room.join("probes", [("p0", ()), ("p1", ()), ("x", ())], version=3)
    room.join("rx", [], version=3)
    held: dict[int, list[int]] = {}
    held_v2: dict[int, list[int]] = {}
    members: set[int] = set()  # what the room has announced, as the runner waits for
    seen, seen_v2 = [], []
    for k in range(1, 600):  # past the wrap of the x code at 255
        room.update("probes", k % 2, Fields(gaze=counter_gaze(k), head=(float(k % 7), 0.0, 0.0)))
        room.update("probes", 2, Fields(gaze=(0.0, (k % 5) / 127)))
        f = room.flush()
        assert f is not None
        seen += mien_probe(f.frame_for(3), 2, held, members)
        seen_v2 += mien_probe(f.frame, 2, held_v2)
        if k == 300:  # a Snapshot resets what is held, mid-stream
            before = {s: list(v) for s, v in held.items()}
            held.clear()
            assert mien_probe(room.snapshot(), 2, held) == [] and held == before
        assert mien_counts(f.frame_for(3)) == mien_counts(f.frame) == 2
    assert members == {0, 1, 2}
    room.leave("rx")
    room.join("gone", [("y", ())], version=3)
    f = room.flush()
    assert f is not None
    mien_probe(f.frame_for(3), 2, held, members)
    assert members == {0, 1, 2, 3}
    want = [(k % 2, k) for k in range(1, 600)]
    assert seen == want and seen_v2 == want


def test_a_batch_counts_from_its_size_not_its_first_bytes() -> None:
    """The bots look at a message's first 64 bytes and its size; a batching peer's message
    of 200 concatenated 13-byte states is 200 updates (counting the 64 bytes gave 4, and
    the sweep showed the batching peer delivering a twentieth of what it did)."""
    from mien_loadtest.wire import TARGET

    batch = b"".join(bytes([s % 256, s // 256]) + bytes(11) for s in range(200))
    counts = TARGET["batching"].counts
    assert counts(batch[:64], len(batch)) == 200
    assert TARGET["mien"].counts(b"\x82\x00\x01\x00", 4) == 2
