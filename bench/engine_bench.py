"""Engine benchmark: texture coordinates for many avatars per frame (advance + evaluate),
mien's vectorised engine side by side with a per-avatar loop (what a direct port of the
method would do), measured in the same run on the same states.

    .venv/bin/python bench/engine_bench.py [--avatars 10000] [--repeat 15]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from mien_face.animation import Evaluator, advance, rates, state
from mien_face.expressions import default_library
from mien_face.mesh import default_mesh


def per_avatar_loop(lib, states, base, ipd):  # type: ignore[no-untyped-def]
    """The peer: one avatar and one expression at a time."""
    e = lib.count
    out = []
    for i in range(states.shape[0]):
        uv = base.copy()
        for k in range(e):
            w = states[i, k]
            if w:
                uv += w * lib.displacement[k] * ipd
        for side in range(2):
            if states[i, e + side]:
                uv += states[i, e + side] * lib.eyelids[side] * ipd
        out.append(uv)
    return out


def timed(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    best = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best.append(time.perf_counter() - t)
    return float(np.median(best)) * 1000


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--avatars", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    lib, mesh = default_library(), default_mesh()
    ev = Evaluator(lib)
    n = args.avatars
    rng = np.random.default_rng(0)
    names = lib.names
    targets = np.stack(
        [
            state(
                lib,
                expressions={
                    names[int(k)]: float(rng.uniform()) for k in rng.choice(8, 2, replace=False)
                },
                eyes=tuple(rng.uniform(0, 1, 2)),
                gaze=tuple(rng.uniform(-1, 1, 2)),
                head=tuple(rng.uniform(-20, 20, 3)),
            )
            for _ in range(n)
        ]
    )
    cur = np.zeros_like(targets)
    speed = np.full(n, lib.gaze_speed)
    r = rates(lib)
    base = mesh.uv_default
    ipd = mesh.ipd_uv_default

    def mien64() -> None:
        s = advance(cur, targets, 1 / 60, r, speed)
        ev.evaluate(s, base, ipd)

    def mien32() -> None:
        s = advance(cur, targets, 1 / 60, r, speed)
        ev.evaluate(s, base, ipd, dtype=np.float32)

    s_now = advance(cur, targets, 1 / 60, r, speed)
    t64 = timed(mien64, args.repeat)
    t32 = timed(mien32, args.repeat)
    tpeer = timed(lambda: per_avatar_loop(lib, s_now, base, ipd), max(2, args.repeat // 5))
    g = ev.evaluate(s_now, base, ipd)
    ref = per_avatar_loop(lib, s_now[:50], base, ipd)
    err = max(float(np.abs(g.uv[i] - ref[i]).max()) for i in range(50))
    print(f"machine: {platform.processor() or platform.machine()}, numpy {np.__version__}")
    print(
        f"{n} avatars, {mesh.vertex_count} vertices, {lib.count} expressions; "
        f"median of {args.repeat} runs (peer: {max(2, args.repeat // 5)})"
    )
    print(f"{'variant':<38}{'ms/frame':>10}{'vs peer':>10}")
    for label, t in (
        ("mien advance+evaluate float64", t64),
        ("mien advance+evaluate float32", t32),
        ("peer: per-avatar loop (float64)", tpeer),
    ):
        print(f"{label:<38}{t:>10.2f}{tpeer / t:>9.1f}x")
    print(f"max |mien - peer| over 50 avatars: {err:.2e}")


if __name__ == "__main__":
    main()
