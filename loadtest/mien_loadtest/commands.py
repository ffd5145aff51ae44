"""``mien loadtest``: the command line of the load test (registered by the ``mien`` CLI
through its PLUGINS list)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import Any

from mien_loadtest import report
from mien_loadtest.errors import LoadTestError
from mien_loadtest.runner import LIMITS, SCRIPTS, SPREADS, Options, run
from mien_loadtest.wire import TARGETS


def _terminated(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def cmd_loadtest(args: argparse.Namespace) -> int:
    opts = Options(
        rooms=args.rooms,
        avatars=args.avatars,
        clients=args.clients,
        script=args.script,
        duration=args.duration,
        server=args.server,
        spawn=args.spawn,
        target=args.target,
        tick_hz=args.tick_hz,
        processes=args.processes,
        progress=not args.quiet,
        spread=args.spread or ("members" if args.nodes > 1 else "rooms"),
        nodes=args.nodes,
        taskset=args.taskset,
        pin=args.pin,
        bots_nice=args.bots_nice,
        server_args=["--loop", args.loop] if args.loop else [],
    )
    if args.loop and not args.spawn:
        print("mien loadtest: --loop is for --spawn (start your server with it)", file=sys.stderr)
        return 2
    # a SIGTERM (timeout(1), a CI runner) unwinds like Ctrl-C, so the servers and bot
    # processes this run started are stopped on the way out, not left running
    signal.signal(signal.SIGTERM, _terminated)
    try:
        doc = run(opts)
    except LoadTestError as e:
        print(f"mien loadtest: {e}", file=sys.stderr)
        return 2
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    if args.plot is not None:
        report.plot(doc, None, args.plot)
    lat = doc["latency_ms"]
    cpu = doc["server_cpu_us_per_delivered"]
    print(
        f"{doc['rooms']} x {doc['avatars_per_room']} avatars, {doc['receivers']} receivers, "
        f"{opts.script}: {doc['ws_bytes_per_avatar_per_receiver']:.1f} B/s per avatar per "
        f"receiver (ws), {doc['tcp_bytes_per_avatar_per_receiver']:.1f} (tcp); "
        f"{doc['delivered_updates_per_s']:,.0f} updates/s delivered; "
        f"{'n/a' if cpu is None else f'{cpu:.3f}'} us server CPU each; latency p50 "
        f"{lat['p50']:.1f} ms p99 {lat['p99']:.1f} ms; errors {sum(doc['errors'].values())}"
    )
    print(summary(doc))
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _frames(f: dict[str, Any]) -> str:
    fps, gap, ticks = f["frames_per_s"], f["max_gap_ms"], f["max_gap_ticks"]
    return (
        f"frames/s per receiver min {fps['min']:.1f} p50 {fps['p50']:.1f}; largest gap per "
        f"receiver p50 {gap['p50']:.0f} p99 {gap['p99']:.0f} max {gap['max']:.0f} ms "
        f"({ticks['p50']:.2f} / {ticks['p99']:.2f} / {ticks['max']:.2f} ticks)"
    )


def summary(doc: dict[str, Any]) -> str:
    """The per-receiver frames, the CPU split and, with several servers, each node."""
    srv = doc["server_cpu_cores"]
    cpus = doc["cpus"]
    where = (
        f" (server CPUs {cpus['server']}, bots {cpus['bots']})"
        if doc["options"].get("taskset") or doc["options"].get("pin")
        else ""
    )
    lines = [
        _frames(doc["receivers_frames"]),
        f"CPU: server {'n/a' if srv is None else f'{srv:.2f}'} cores, bots "
        f"{doc['bots_cpu_cores']:.2f} cores ({doc['bot_processes']} processes){where}",
    ]
    if len(doc["nodes"]) > 1:
        for i, n in enumerate(doc["nodes"]):
            c = n["server_cpu_cores"]
            lines.append(
                f"node {i} {n['url']}: {n['receivers']} receivers, "
                f"{n['delivered_updates_per_s']:,.0f} updates/s, CPU "
                f"{'n/a' if c is None else f'{c:.2f}'} cores; {_frames(n)}"
            )
    return "\n".join(lines)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "loadtest",
        help="load a server on this machine with bots and measure it",
        description="Drive a mien server on 127.0.0.1 (or one started for the run) with "
        "bots spread over several processes; write the figures to a JSON file. "
        f"Bounded: at most {LIMITS['rooms']} rooms, {LIMITS['avatars']} avatars per room, "
        f"{LIMITS['clients']} clients, {LIMITS['duration']:g} s.",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--server",
        help="server URL on this machine, e.g. http://127.0.0.1:8000; several, comma "
        "separated, spread the load over them (--spread)",
    )
    where.add_argument(
        "--spawn", action="store_true", help="start mien serve on a free port, temporary data"
    )
    p.add_argument("--rooms", type=int, default=1, help="rooms (default 1)")
    p.add_argument("--avatars", type=int, default=10, help="avatars per room (default 10)")
    p.add_argument(
        "--clients", type=int, default=None, help="connections per room (default: one per avatar)"
    )
    p.add_argument("--script", choices=SCRIPTS, default="meeting", help="what the avatars do")
    p.add_argument("--duration", type=float, default=10.0, help="seconds of scripts (default 10)")
    p.add_argument("--out", type=Path, required=True, help="the result JSON file")
    p.add_argument("--plot", type=Path, default=None, help="also draw a summary PNG")
    p.add_argument("--target", choices=TARGETS, default="mien", help=argparse.SUPPRESS)
    p.add_argument("--tick-hz", type=float, default=30.0, help="script tick rate (default 30)")
    p.add_argument("--processes", type=int, default=None, help="bot processes (default: by size)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--spread",
        choices=SPREADS,
        default=None,
        help="with several servers: each room on one server, round robin (rooms, the "
        "default for --server lists), or each room's members over the servers, round robin "
        "(members: for servers that share rooms; the default for --nodes)",
    )
    p.add_argument(
        "--nodes",
        type=int,
        default=1,
        help="with --spawn: start this many mien serve sharing one store, the secret and a "
        "redis-server of the run's own (issue 13's cluster), members spread over them",
    )
    pin = p.add_mutually_exclusive_group()
    pin.add_argument(
        "--taskset",
        metavar="SERVER_CPUS:BOT_CPUS",
        default=None,
        help="run the server(s) on some CPUs and the bots on others, e.g. 0:1 or 0-1:2-7",
    )
    pin.add_argument(
        "--pin", action="store_true", help="the server(s) on the first CPU, the bots on the rest"
    )
    p.add_argument(
        "--bots-nice",
        type=int,
        default=0,
        metavar="N",
        help="run the bots N nicer than this command (0..19): they yield the CPU to the "
        "server when both are runnable (default 0)",
    )
    p.add_argument(
        "--loop",
        choices=("asyncio", "uvloop"),
        default=None,
        help="with --spawn: the server's event loop (mien serve --loop)",
    )
    p.set_defaults(func=cmd_loadtest)
