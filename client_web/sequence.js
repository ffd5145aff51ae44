// Frame sequencing: RoomFrames count seq modulo 2**16 within an epoch; anything but the
// next seq of the same epoch means missed frames and a SnapshotRequest
// (mirrors protocol/mien_protocol/sequence.py).
export const SEQ_MODULUS = 1 << 16;

export const nextSeq = (seq) => (seq + 1) % SEQ_MODULUS;

export const isNext = (prevEpoch, prevSeq, epoch, seq) =>
  epoch === prevEpoch && seq === nextSeq(prevSeq);
