"""Frame sequencing: RoomFrames count ``seq`` modulo 2**16 within an ``epoch``; a receiver
that sees anything but the next seq of the same epoch has missed frames (or the room was
reset) and must ask for a Snapshot. This module is the one place that arithmetic lives."""

from __future__ import annotations

SEQ_MODULUS = 1 << 16


def next_seq(seq: int) -> int:
    """The seq of the frame after ``seq`` (65535 is followed by 0)."""
    return (seq + 1) % SEQ_MODULUS


def is_next(prev_epoch: int, prev_seq: int, epoch: int, seq: int) -> bool:
    """True when frame (epoch, seq) directly follows frame (prev_epoch, prev_seq); a
    Snapshot's (epoch, seq) counts as the frame it was taken after."""
    return epoch == prev_epoch and seq == next_seq(prev_seq)
