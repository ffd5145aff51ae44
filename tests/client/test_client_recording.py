"""The recording format: what is written reads back the same (frames, snapshots, each
avatar's asset hashes once); a truncated, corrupt or foreign file gives a RecordingError
that says where, and ``salvage`` keeps the intact prefix."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from mien_client.errors import RecordingError
from mien_client.recording import MAGIC, RecordingWriter, avatar_seconds, read_recording
from mien_protocol.codec import encode, encode_control
from mien_protocol.messages import AvatarEntry, Fields, Join, Member, RoomFrame, Roster, Snapshot

SHA = "/assets/" + "ab" * 32


def write(path: Path, frames: int = 20) -> None:
    w = RecordingWriter(path, {"server": "http://x", "room": "r"})
    t = w.t0
    members = (Member(0, "alice", (("texture.png", SHA), ("uvset.json", SHA))),)
    roster = encode_control(Roster(1, "r", members, (), "lib"))
    w.message(roster, t)
    w.message(encode(Snapshot(1, 0, (), (Join(0, "alice"),))), t)
    w.message(roster, t + 0.01)  # the same roster again costs nothing
    for k in range(1, frames + 1):
        f = RoomFrame(1, k, (AvatarEntry(0, Fields(gaze=(k / 40, 0.0))),))
        w.message(encode(f), t + k * 0.5)
    w.message(b"\x05\x00\x00\x00\x00", t + 11)  # a Pong: not kept
    w.close()


def test_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "a.rec"
    write(p)
    rec = read_recording(p)
    assert rec.complete and rec.frames == 20 and rec.header["room"] == "r"
    assert rec.avatars == {"alice": {"texture.png": SHA, "uvset.json": SHA}}
    assert rec.room == {"room": "r", "expression_library": "lib"}
    frames = [e for e in rec.entries if isinstance(e.message, RoomFrame)]
    assert frames[3].t == pytest.approx(2.0) and frames[3].message.seq == 4
    assert avatar_seconds(rec) == pytest.approx(rec.duration, abs=0.01)
    # a one-gaze frame is 8 bytes on the wire; a record adds kind, time, length, CRC
    write(tmp_path / "empty.rec", frames=0)
    assert (
        p.stat().st_size - (tmp_path / "empty.rec").stat().st_size <= 20 * (8 + 8) + 8
    )  # + the END record's longer duration


def test_truncated_file_says_where_and_salvage_keeps_the_prefix(tmp_path: Path) -> None:
    p = tmp_path / "a.rec"
    write(p)
    data = p.read_bytes()
    for cut in (len(data) - 3, len(data) - 80, len(MAGIC) + 5):
        p.write_bytes(data[:cut])
        with pytest.raises(RecordingError) as e:
            read_recording(p)
        assert "truncated" in e.value.message
        assert "record" in e.value.message
    p.write_bytes(data[: len(data) - 80])
    rec = read_recording(p, salvage=True)
    assert not rec.complete and 10 < rec.frames < 20


def test_corrupt_byte_fails_its_checksum(tmp_path: Path) -> None:
    p = tmp_path / "a.rec"
    write(p)
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x10
    p.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"record \d+ at byte \d+ .*checksum"):
        read_recording(p)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "not a mien recording"),
        (b"PK\x03\x04 zip", "not a mien recording"),
        (b"MIENREC\x02", "format b'\\x02'"),
        (MAGIC, "no END record"),
    ],
)
def test_foreign_files(tmp_path: Path, content: bytes, message: str) -> None:
    p = tmp_path / "x.rec"
    p.write_bytes(content)
    with pytest.raises(RecordingError) as e:
        read_recording(p)
    assert message in e.value.message


def test_writer_flushes_as_it_goes(tmp_path: Path) -> None:
    p = tmp_path / "live.rec"
    w = RecordingWriter(p, {}, flush_every=0.0)
    w.message(encode(Snapshot(1, 0)), time.monotonic())
    rec = read_recording(p, salvage=True)  # readable while still being written
    assert len(rec.entries) == 1 and not rec.complete
    w.close()
