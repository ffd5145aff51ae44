"""The sweep of docs/PERFORMANCE.md: one room of N avatars, every avatar changing every
30 Hz tick (the ``continuous`` script), for mien and its three peers (bench/peers: the
batching ``websockets`` server, the strongest; the naive FastAPI relay; the plain
``websockets`` broadcaster), all driven by the same load-test bots (``mien_loadtest``)
with the same script content, every peer with TCP_NODELAY as mien has. Prints one table
(per receiver: frames a second and the largest gap between frames; the server's and the
bots' CPU apart) and the ratios mien/peer, the batching peer first; writes the results
as JSON and one plot.

``--pin`` (or ``--taskset 0:1``) runs every server on its CPUs and the bots on the others;
``--loops asyncio uvloop`` runs mien once on each event loop (rows ``mien`` and
``mien/uvloop``; the ratios use the first).

Bounded: every run has a fixed duration and a fresh server; ``--quick`` (N = 10, 50, 200,
4 s each) takes under 3 minutes, the full sweep (N = 10, 30, 50, 100, 200, 8 s each) under
12. Usage: ``python bench/sweep.py [--quick] [--pin] [--out docs/perf_sweep.json]
[--plot docs/perf_sweep.png] [--n 500 1000]``."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mien_loadtest.runner import Options, run

HERE = Path(__file__).resolve().parent
PEERS = {
    "batching": HERE / "peers" / "batching.py",
    "naive": HERE / "peers" / "naive_relay.py",
    "websockets": HERE / "peers" / "ws_broadcast.py",
}
TARGETS = ("mien", "batching", "naive", "websockets")


@contextlib.contextmanager
def peer(target: str) -> Iterator[int]:
    # the peer's stderr goes to a file: asyncio logs every send to a bot that has gone
    # at the end of a run, which is noise here; shown if the peer fails to start
    log = tempfile.TemporaryFile("w+")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(
        [sys.executable, str(PEERS[target])], stdout=subprocess.PIPE, stderr=log, text=True
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if not line.startswith("PORT "):
            log.seek(0)
            raise RuntimeError(f"{target} peer did not start: {line!r} {log.read()[-800:]}")
        time.sleep(0.3)
        yield int(line.split()[1])
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def one(
    target: str,
    n: int,
    seconds: float,
    script: str,
    taskset: str | None = None,
    pin: bool = False,
    loop: str = "asyncio",
) -> dict[str, Any]:
    opts = Options(
        avatars=n,
        script=script,
        duration=seconds,
        target=target,
        progress=False,
        taskset=taskset,
        pin=pin,
    )
    if target == "mien":
        opts.spawn = True
        opts.server_args = ["--loop", loop]
        return run(opts)
    with peer(target) as port:
        opts.server = f"ws://127.0.0.1:{port}/ws"
        return run(opts)


ROW = (
    ("delivered/s", "delivered_updates_per_s", "{:>11,.0f}"),
    ("ws B/s/av/rx", "ws_bytes_per_avatar_per_receiver", "{:>12.1f}"),
    ("tcp B/s/av/rx", "tcp_bytes_per_avatar_per_receiver", "{:>13.1f}"),
    ("B/update", "ws_bytes_per_delivered_update", "{:>8.2f}"),
    ("CPU us/upd", "server_cpu_us_per_delivered", "{:>10.3f}"),
    ("srv cores", "server_cpu_cores", "{:>9.2f}"),
    ("bot cores", "bots_cpu_cores", "{:>9.2f}"),
    ("age p50 ms", "p50", "{:>10.1f}"),
    ("age p99 ms", "p99", "{:>10.1f}"),
    ("fps/rx min", "fps_min", "{:>10.1f}"),
    ("fps/rx p50", "fps_p50", "{:>10.1f}"),
    ("gap p50 tk", "gap_p50", "{:>10.2f}"),
    ("gap p99 tk", "gap_p99", "{:>10.2f}"),
    ("gap max tk", "gap_max", "{:>10.2f}"),
)


def _get(doc: dict[str, Any], key: str) -> float:
    if key in ("p50", "p99"):
        return float(doc["latency_ms"][key])
    f = doc.get("receivers_frames")
    if key.startswith("fps_") and f:
        return float(f["frames_per_s"][key[4:]])
    if key.startswith("gap_") and f:
        return float(f["max_gap_ticks"][key[4:]])
    v = doc.get(key)
    return float("nan") if v is None else float(v)


RATIO_PEERS = ("batching", "websockets", "naive")  # the strongest first


def table(rows: list[dict[str, Any]]) -> str:
    head = f"{'N':>5} {'target':>11} " + " ".join(f"{h:>{len(f.format(0))}}" for h, _, f in ROW)
    head += f" {'load':>5}"
    lines = [head]
    for r in rows:
        d = r["result"]
        cells = " ".join(f.format(_get(d, k)) for _, k, f in ROW)
        la = d.get("load_average") or [float("nan")]
        lines.append(f"{r['n']:>5} {r['target']:>11} {cells} {la[0]:>5.2f}")
    lines.append("")
    lines.append(
        "age = latency: a probe update's send to its arrival; fps/rx = frames a second each "
        "receiver read (min, median over receivers); gap = each receiver's largest gap "
        "between frames, in 1/30 s ticks (median, p99, max over receivers)"
    )
    lines.append("")
    lines.append(
        "ratios mien / peer, the strongest peer first (delivered: higher is better; bytes, "
        "CPU, p99, gap: lower is)"
    )
    lines.append(
        f"{'N':>5} {'peer':>11} {'delivered':>10} {'B/update':>9} {'CPU/upd':>8} {'p99':>6} "
        f"{'gap p99':>8}"
    )
    by = {(r["n"], r["target"]): r["result"] for r in rows}
    for n in sorted({r["n"] for r in rows}):
        m = by.get((n, "mien"))
        for p in RATIO_PEERS:
            q = by.get((n, p))
            if m is None or q is None:
                continue
            ratio = [
                _get(m, k) / _get(q, k) if _get(q, k) else float("nan")
                for k in (
                    "delivered_updates_per_s",
                    "ws_bytes_per_delivered_update",
                    "server_cpu_us_per_delivered",
                    "p99",
                    "gap_p99",
                )
            ]
            r0, r1, r2, r3, r4 = ratio
            lines.append(f"{n:>5} {p:>11} {r0:>10.2f} {r1:>9.2f} {r2:>8.2f} {r3:>6.2f} {r4:>8.2f}")
    return "\n".join(lines)


def plot(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 5, figsize=(20, 4))
    panels = (
        ("delivered_updates_per_s", "delivered avatar-updates/s", True),
        ("ws_bytes_per_avatar_per_receiver", "ws bytes/s per avatar per receiver", True),
        ("server_cpu_us_per_delivered", "server CPU us per delivered update", True),
        ("p99", "p99 latency = arrival age (ms)", True),
        ("gap_p99", "largest gap between frames per receiver, p99 (ticks)", True),
    )
    for ax, (key, label, log) in zip(axes, panels, strict=True):
        targets = sorted({r["target"] for r in rows}, key=lambda t: (t not in TARGETS, t))
        styles = ("o-", "D-.", "s--", "^:", "v-")
        for target, style in zip(targets, styles, strict=False):
            pts = sorted((r["n"], _get(r["result"], key)) for r in rows if r["target"] == target)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=target)
        if key == "delivered_updates_per_s":
            ns = sorted({r["n"] for r in rows})
            ax.plot(ns, [30 * n * n for n in ns], color="grey", lw=0.8, label="30 N² (all)")
        ax.set_xscale("log")
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("N avatars in the room")
        ax.set_title(label, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _terminated(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)  # unwind: the run's servers and bots are stopped


def main() -> int:
    signal.signal(signal.SIGTERM, _terminated)
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="N = 10, 50, 200, 4 s each")
    ap.add_argument("--n", type=int, nargs="*", default=None, help="room sizes to run")
    ap.add_argument("--seconds", type=float, default=None, help="duration of each run")
    ap.add_argument("--targets", nargs="*", default=list(TARGETS), choices=TARGETS)
    ap.add_argument("--script", default="continuous")
    ap.add_argument("--out", type=Path, default=None, help="results JSON")
    ap.add_argument("--plot", type=Path, default=None, help="plot PNG")
    pin = ap.add_mutually_exclusive_group()
    pin.add_argument("--pin", action="store_true", help="servers on CPU 0, bots on the rest")
    pin.add_argument("--taskset", default=None, help="SERVER_CPUS:BOT_CPUS, e.g. 0:1")
    ap.add_argument(
        "--loops",
        nargs="+",
        default=["asyncio"],
        choices=("asyncio", "uvloop"),
        help="mien's event loop(s): one mien row each (the first is 'mien')",
    )
    args = ap.parse_args()
    ns = args.n or ([10, 50, 200] if args.quick else [10, 30, 50, 100, 200])
    seconds = args.seconds or (4.0 if args.quick else 8.0)
    rows: list[dict[str, Any]] = []
    t0 = time.time()
    runs: list[tuple[str, str]] = []  # (row label, target)
    for target in args.targets:
        if target == "mien":
            runs += [("mien" if i == 0 else f"mien/{lp}", lp) for i, lp in enumerate(args.loops)]
        else:
            runs.append((target, ""))
    for n in ns:
        for label, loop in runs:
            target = "mien" if label.startswith("mien") else label
            result = one(target, n, seconds, args.script, args.taskset, args.pin, loop or "asyncio")
            rows.append({"n": n, "target": label, "result": result})
            lat = result["latency_ms"]
            print(
                f"N={n:<5} {label:<11} {result['delivered_updates_per_s']:>11,.0f} upd/s  "
                f"p99 {lat['p99']:6.1f} ms  load {os.getloadavg()[0]:.2f}  "
                f"({time.time() - t0:.0f} s)",
                flush=True,
            )
    print()
    print(table(rows))
    uname = os.uname()
    where = "bots on the same machine"
    if args.pin or args.taskset:
        c = rows[-1]["result"]["cpus"]
        where = f"servers on CPUs {c['server']}, bots on CPUs {c['bots']}"
    title = (
        f"{args.script} script, one room, 30 Hz; {os.cpu_count()} CPUs ({uname.machine}), "
        f"{where}; load average at the end {os.getloadavg()[0]:.2f}"
    )
    if args.out is not None:
        args.out.write_text(json.dumps({"title": title, "rows": rows}, indent=1) + "\n")
    if args.plot is not None:
        plot(rows, args.plot, title)
    print(f"\n{title}; {time.time() - t0:.0f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
