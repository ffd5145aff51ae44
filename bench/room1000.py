"""One big room on one ``mien serve`` process against the same room on two processes that
share it through Redis (issue 13's cluster, server/mien_server/cluster.py: the owner node
flushes each frame once and publishes it; each node writes those same bytes to its own
members), in the same run, with the same bots and script.

    .venv/bin/python bench/room1000.py                 # N = 1000, continuous, 12 s a run
    .venv/bin/python bench/room1000.py --avatars 300 --duration 8 --rounds 2 --out r.json

Each configuration is one ``mien loadtest --spawn --nodes K --spread members`` run
(``mien_loadtest.runner``: K servers sharing a seeded store, the secret and a redis-server
of the run's own; the room's members alternate between them). Prints, per configuration:
delivered updates/s, the receivers' frames a second (min, p50) and their largest gaps in
ticks of 1/30 s (p50, p99, max, over every receiver), the servers' CPU (cores, summed and
per process), the bots' CPU and the load average. ``--rounds`` alternates the two
configurations; ``--pin`` runs the servers on the first CPU(s) and the bots on the rest
(the loadtest's ``--pin``). Needs ``redis-server`` on PATH."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from mien_loadtest import runner


def run_config(nodes: int, a: Any) -> dict[str, Any]:
    """One load test of one room of ``a.avatars`` on ``nodes`` spawned servers."""
    opts = runner.Options(
        avatars=a.avatars,
        script=a.script,
        duration=a.duration,
        spawn=True,
        nodes=nodes,
        spread="members",
        pin=a.pin,
        progress=not a.quiet,
    )
    return runner.run(opts)


def row(name: str, doc: dict[str, Any]) -> str:
    rf = doc.get("receivers_frames") or {}
    fps = rf.get("frames_per_s") or {}
    gap = rf.get("max_gap_ticks") or {}
    nodes = doc.get("nodes") or []
    per = "/".join(f"{n['server_cpu_cores']:.2f}" for n in nodes if "server_cpu_cores" in n)
    per = per or f"{doc.get('server_cpu_cores', float('nan')):.2f}"
    load = doc.get("load_average") or [float("nan")]
    return (
        f"{name:>11} {doc.get('delivered_updates_per_s', float('nan')):>13,.0f} "
        f"{fps.get('min', float('nan')):>6.1f} {fps.get('p50', float('nan')):>6.1f} "
        f"{gap.get('p50', float('nan')):>6.2f} {gap.get('p99', float('nan')):>6.2f} "
        f"{gap.get('max', float('nan')):>6.2f} {doc.get('server_cpu_cores', float('nan')):>6.2f}"
        f" {per:>11} {doc.get('bots_cpu_cores', float('nan')):>5.2f} {load[0]:>5.2f}"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--avatars", type=int, default=1000, help="members of the room (default 1000)")
    p.add_argument("--script", default="continuous", help="bot script (default continuous)")
    p.add_argument("--duration", type=float, default=12.0, help="seconds per run (default 12)")
    p.add_argument("--rounds", type=int, default=1, help="1-process/2-process pairs (default 1)")
    p.add_argument("--out", type=Path, default=None, help="also write every result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--pin", action="store_true", help="servers and bots on different CPUs")
    a = p.parse_args()
    if not 2 <= a.avatars <= 2000 or not 2 <= a.duration <= 60 or not 1 <= a.rounds <= 5:
        p.error("--avatars 2..2000, --duration 2..60, --rounds 1..5")
    started = time.time()
    results: list[tuple[str, dict[str, Any]]] = []
    for _ in range(a.rounds):
        for n in (1, 2):
            name = f"{n} process" + ("es" if n > 1 else "")
            doc = run_config(n, a)
            results.append((name, doc))
            print(row(name, doc), file=sys.stderr, flush=True)
    print(
        f"\none room of {a.avatars}, {a.script} script, {a.duration:g} s a run; receivers' "
        "frames/s and largest gap (ticks of 1/30 s) over every receiver; CPU in cores\n"
    )
    print(
        "     config   delivered/s fps.mn fps.50 gap.50 gap.99 gap.mx  srvCPU  per-proc  bots  load"
    )
    for name, doc in results:
        print(row(name, doc))
    print(f"\n{os.cpu_count()} CPUs; {time.time() - started:.0f} s in all")
    if a.out is not None:
        a.out.write_text(json.dumps([{"config": n, **d} for n, d in results], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
