"""Quantisation, field merging, sequencing, local errors and the wire sizes SPEC.md
promises for the bandwidth scripts."""

from __future__ import annotations

import math

import pytest

from mien_protocol.codec import decode, encode, encode_room_frame, room_frame_update_count
from mien_protocol.errors import LocalProtocolError
from mien_protocol.messages import (
    DEFAULT_FIELDS,
    AvatarEntry,
    Fields,
    Join,
    Ping,
    RoomFrame,
    Snapshot,
    StateUpdate,
)
from mien_protocol.quant import (
    angle_code,
    eyelid_code,
    gaze_code,
    quantise,
    speed_code,
    weight_code,
)
from mien_protocol.sequence import is_next, next_seq

WS_HEADER = 2  # server -> client frames under 126 bytes: FIN/opcode byte + length byte


def test_rounding_is_half_up_like_javascript_math_round() -> None:
    # Python's round() rounds half to even (2.5 -> 2); the wire rounds half up (2.5 -> 3).
    assert gaze_code(2.5 / 127) == 3
    assert gaze_code(-2.5 / 127) == -2
    assert angle_code(-0.5) == 0 and angle_code(0.5) == 1


def test_values_are_clamped_to_their_ranges() -> None:
    assert weight_code(1.7) == 255 and weight_code(-0.3) == 0
    assert eyelid_code(2.0) == 15 and eyelid_code(-1.0) == 0
    assert gaze_code(-3.0) == -127 and gaze_code(3.0) == 127
    assert speed_code(100.0) == 255 and speed_code(12.0) == 48
    assert angle_code(400.0) == 127 and angle_code(-400.0) == -127


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_a_local_error(bad: float) -> None:
    with pytest.raises(LocalProtocolError, match="not a finite number"):
        encode(StateUpdate(0, Fields(head=(0.0, bad, 0.0))))


def test_expressions_are_sorted_and_zero_weights_dropped() -> None:
    f = quantise(Fields(expressions=((6, 0.5), (1, 0.001), (4, 1.0))))
    assert f.expressions == ((4, 1.0), (6, 128 / 255))


@pytest.mark.parametrize(
    ("fields", "fragment"),
    [
        (Fields(expressions=((4, 0.5), (4, 0.2))), "listed twice"),
        (Fields(expressions=((256, 0.5),)), "not in 0..255"),
        (Fields(), "no fields"),
    ],
)
def test_unencodable_fields_are_a_local_error(fields: Fields, fragment: str) -> None:
    with pytest.raises(LocalProtocolError, match=fragment):
        encode(StateUpdate(0, fields))


@pytest.mark.parametrize(
    ("msg", "fragment"),
    [
        (StateUpdate(4096, Fields(wrinkle=0.1)), "slot 4096"),
        (RoomFrame(0, 65536), "seq 65536"),
        (RoomFrame(-1, 0), "epoch -1"),
        (RoomFrame(0, 0, (AvatarEntry(1, Fields(wrinkle=0.1)),) * 2), "two entries"),
        (RoomFrame(0, 0, (AvatarEntry(1, Fields(wrinkle=0.1)),), (), (1,)), "leaves"),
        (RoomFrame(0, 0, (), (Join(1, "é"),)), "printable ASCII"),
        (RoomFrame(0, 0, (), (Join(1, "a"), Join(1, "b"))), "twice"),
        (Snapshot(0, 0, (AvatarEntry(1, DEFAULT_FIELDS),)), "not a member"),
        (Ping(2**32), "nonce"),
    ],
)
def test_unencodable_messages_are_a_local_error(msg: object, fragment: str) -> None:
    with pytest.raises(LocalProtocolError, match=fragment) as info:
        encode(msg)  # type: ignore[arg-type]
    assert info.value.code == 1011


def test_merge_takes_the_latest_present_value_per_field() -> None:
    older = Fields(gaze=(0.1, 0.1), eyes=(1.0, 1.0), expressions=((4, 1.0),))
    newer = Fields(gaze=(0.5, 0.5), expressions=())
    merged = older.merge(newer)
    assert merged == Fields(gaze=(0.5, 0.5), eyes=(1.0, 1.0), expressions=())
    assert DEFAULT_FIELDS.merge(newer).is_full()


def test_a_left_and_rejoined_slot_may_be_updated_in_the_same_frame() -> None:
    frame = RoomFrame(1, 2, (AvatarEntry(4, DEFAULT_FIELDS),), (Join(4, "newcomer"),), (4,))
    assert decode(encode(frame)) == quantise(frame)


def test_seq_wraps_and_epoch_change_breaks_the_chain() -> None:
    assert next_seq(65535) == 0
    assert is_next(3, 65535, 3, 0)
    assert not is_next(3, 10, 3, 12)
    assert not is_next(3, 10, 4, 11)


# -- the byte counts of SPEC.md, "Bandwidth" ---------------------------------------------

GAZE = AvatarEntry(0, Fields(gaze=(0.3, -0.1)))
BLINK = AvatarEntry(0, Fields(eyes=(1.0, 1.0)))
EXPRESSION_BLEND = AvatarEntry(0, Fields(expressions=((4, 0.7), (7, 0.3))))
EXPRESSION_ONE = AvatarEntry(0, Fields(expressions=((4, 1.0),)))
TRACKING = Fields(eyes=(0.1, 0.1), gaze=(0.2, 0.0), head=(15.0, -5.0, 2.0))


def _ws(entries: list[AvatarEntry], seq: int = 20000, epoch: int = 3) -> int:
    return WS_HEADER + len(encode_room_frame(epoch, seq, entries))


def test_meeting_script_frame_sizes() -> None:
    assert _ws([GAZE]) == 10
    assert _ws([BLINK]) == 9
    assert _ws([EXPRESSION_ONE]) == 10
    assert _ws([EXPRESSION_BLEND]) == 12
    # one avatar, no two events in one tick: 2 gaze + 0.5 blink + 0.5 expression frames/s
    per_second = 2 * _ws([GAZE]) + 0.5 * _ws([BLINK]) + 0.5 * _ws([EXPRESSION_BLEND])
    assert per_second == 30.5


@pytest.mark.parametrize(("avatars", "bytes_per_avatar_second"), [(1, 420), (8, 236.25)])
def test_continuous_script_sizes(avatars: int, bytes_per_avatar_second: float) -> None:
    entries = [AvatarEntry(s, TRACKING) for s in range(avatars)]
    frame = _ws(entries)
    assert frame == WS_HEADER + 4 + 8 + 7 * (avatars - 1)
    assert frame * 30 / avatars == bytes_per_avatar_second


@pytest.mark.parametrize("n", [0, 1, 62, 63, 64, 128])
def test_update_count_is_read_from_the_header(n: int) -> None:
    data = encode_room_frame(1, 1, [AvatarEntry(s, Fields(wrinkle=0.5)) for s in range(n)])
    assert room_frame_update_count(data) == n == len(decode(data).updates)  # type: ignore[union-attr]
