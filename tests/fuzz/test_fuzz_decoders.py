"""The bounded fuzz run of every decoder of outside bytes (tests/fuzz/fuzz_targets.py):
per target, Hypothesis feeds 100 inputs, random bytes and mutations of valid ones (bytes
flipped, cut, repeated, spliced), and the decoder must answer each with its documented
error and nothing else. bench/fuzz.py --seconds N runs the same targets for longer."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from fuzz_targets import TARGETS, seeds
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mien_client.errors import RecordingError
from mien_client.recording import Kind, RecordingWriter, read_recording

# ≤ 20 s for all twelve on a quiet machine; MIEN_FUZZ_EXAMPLES raises it for a longer run
EXAMPLES = int(os.environ.get("MIEN_FUZZ_EXAMPLES", "100"))


@st.composite
def inputs(draw: st.DrawFn, name: str) -> bytes:
    """Random bytes, or a valid seed mutated a few times."""
    if draw(st.booleans()):
        return draw(st.binary(max_size=512))
    data = bytearray(draw(st.sampled_from(seeds(name))))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(("flip", "cut", "insert", "repeat", "splice")))
        at = draw(st.integers(0, len(data)))
        if op == "flip" and data:
            i = min(at, len(data) - 1)
            data[i] = draw(st.integers(0, 255))
        elif op == "cut":
            del data[at : at + draw(st.integers(1, 64))]
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif op == "repeat":
            data[at:at] = data[at : at + draw(st.integers(1, 32))] * draw(st.integers(2, 50))
        else:
            data[at:at] = draw(st.sampled_from(seeds(name)))[: draw(st.integers(1, 64))]
    return bytes(data)


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_decoder_answers_bad_input_with_its_documented_error(name: str) -> None:
    for seed in seeds(name):  # the seeds themselves are valid and decode
        TARGETS[name].run(seed)

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(inputs(name))
    def fuzz(data: bytes) -> None:
        TARGETS[name].run(data)

    fuzz()


def test_recording_with_a_deep_json_record_is_refused(tmp_path: Path) -> None:
    """A crafted file (checksums right) whose ROOM record nests 100,000 deep: refused
    with RecordingError, not a RecursionError (random mutations seldom keep a checksum)."""
    path = tmp_path / "deep.mienrec"
    w = RecordingWriter(path, {})
    w._record(Kind.ROOM, b"[" * 100_000 + b"]" * 100_000, w.t0)
    w.close()
    with pytest.raises(RecordingError, match="nested 100000 levels deep"):
        read_recording(path)
