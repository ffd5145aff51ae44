"""The long fuzz run: every decoder of outside bytes (tests/fuzz/fuzz_targets.py) fed
random bytes and mutations of valid inputs for ``--seconds`` each, in this process.
Prints, per target, the executions and executions per second, and every input that
raised anything but the decoder's documented error (the first of each kind, with its
traceback's last line); exits 1 when there was one.

    .venv/bin/python bench/fuzz.py --seconds 60            # every target, 60 s each
    .venv/bin/python bench/fuzz.py --seconds 10 control binary --seed 7

(The suite's bounded run is tests/fuzz/test_fuzz_decoders.py: Hypothesis, ~150 inputs a
target.) A finding is saved under --out (default bench/fuzz-findings/) as
TARGET-N.bin, to replay with ``python bench/fuzz.py --replay FILE``."""

from __future__ import annotations

import argparse
import logging
import random
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "fuzz"))

from fuzz_targets import TARGETS, seeds  # noqa: E402

INTERESTING = [b"\x00", b"\xff", b"\x7f", b"\x80", b"[", b"{", b'"', b"NaN", b"-1", b"1e999"]


def mutate(rng: random.Random, data: bytes, pool: tuple[bytes, ...]) -> bytes:
    """A few random edits of ``data``: flip, cut, insert, repeat, splice another seed in."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 6)):
        at = rng.randint(0, len(out))
        op = rng.random()
        if op < 0.3 and out:
            out[min(at, len(out) - 1)] = rng.randrange(256)
        elif op < 0.45:
            del out[at : at + rng.randint(1, 64)]
        elif op < 0.6:
            out[at:at] = rng.choice(INTERESTING)
        elif op < 0.7:
            out[at:at] = rng.randbytes(rng.randint(1, 16))
        elif op < 0.85:
            out[at:at] = out[at : at + rng.randint(1, 32)] * rng.randint(2, 200)
        else:
            other = rng.choice(pool)
            a = rng.randint(0, len(other))
            out[at:at] = other[a : a + rng.randint(1, 128)]
    return bytes(out)


def run(name: str, seconds: float, rng: random.Random, out: Path) -> tuple[int, list[str]]:
    target = TARGETS[name]
    pool = seeds(name)
    corpus = list(pool)
    found: dict[str, str] = {}
    n = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if rng.random() < 0.1:
            data = rng.randbytes(rng.randint(0, 256))
        else:
            data = mutate(rng, rng.choice(corpus), pool)
        n += 1
        try:
            target.run(data)
        except Exception as e:  # a finding: not the decoder's documented error
            kind = f"{type(e).__name__} at {traceback.extract_tb(e.__traceback__)[-1].name}"
            if kind not in found:
                out.mkdir(parents=True, exist_ok=True)
                path = out / f"{name}-{len(found)}.bin"
                path.write_bytes(data)
                line = traceback.format_exception_only(e)[-1].strip()[:200]
                found[kind] = f"{kind}: {line} (input {len(data)} B saved to {path})"
        else:
            if len(corpus) < 256 and rng.random() < 0.01:
                corpus.append(data)  # keep some accepted-or-refused inputs to mutate further
    return n, list(found.values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("targets", nargs="*", help=f"default: all ({', '.join(TARGETS)})")
    ap.add_argument("--seconds", type=float, default=30.0, help="per target (default 30)")
    ap.add_argument("--seed", type=int, default=None, help="random seed (default: random)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "fuzz-findings")
    ap.add_argument("--replay", type=Path, nargs="+", help="run saved inputs (TARGET-N.bin)")
    a = ap.parse_args(argv)
    if a.replay:
        for p in a.replay:
            TARGETS[p.name.rsplit("-", 1)[0]].run(p.read_bytes())  # raises on a finding
            print(f"{p}: answered with the documented error")
        return 0
    unknown = [t for t in a.targets if t not in TARGETS]
    if unknown:
        ap.error(f"unknown target(s) {', '.join(unknown)}; known: {', '.join(TARGETS)}")
    logging.disable(logging.WARNING)  # python-osc logs every dgram it cannot parse
    seed = a.seed if a.seed is not None else random.randrange(1 << 32)
    rng = random.Random(seed)
    print(f"fuzz: seed {seed}, {a.seconds:g} s per target")
    print(f"{'target':<14}{'executions':>12}{'exec/s':>10}  findings")
    total = 0
    for name in a.targets or list(TARGETS):
        n, found = run(name, a.seconds, rng, a.out)
        total += len(found)
        print(f"{name:<14}{n:>12}{n / a.seconds:>10.0f}  {len(found) or 'none'}")
        for f in found:
            print(f"    {f}")
    print(f"fuzz: {total} finding(s)")
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
