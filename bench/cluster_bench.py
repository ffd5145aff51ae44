"""Rooms across nodes: one room of N members on 3 ``mien serve`` nodes sharing a
redis-server of the bench's own (never 127.0.0.1:6379), against the same room on one node,
and against the naive design (every node publishes every update, MIEN_CLUSTER_DESIGN=naive)
in the same run.

    .venv/bin/python bench/cluster_bench.py [--n 30] [--seconds 5] [--sweep 50 100 200]
        [--no-naive] [--no-faults] [--no-rates]

Rows: one node at its default frame rate (up to 90 frames a second) and at the cluster's
(one frame a tick); three nodes, the owner design, at its default (one frame a tick, one
frame publish each: MIEN_CLUSTER_FRAME_HZ unset) and at one node's rate
(MIEN_CLUSTER_FRAME_HZ=90); three nodes, every node publishing. The latency goal compares
rows of the same frame rate.

Every member drives its avatar at 30 Hz. Six probe members (two per node; on one node all
six are there) track each other's counters, so each (sender node, receiver node) pair
gives latency samples: the time from the probe's StateUpdate to the frame holding it
at the other probe (p50/p99). The load members (N - 6) run in a separate process and read
frames without decoding them. Per design it prints: latency same node vs across nodes,
Redis publishes and bytes (in, out; Redis INFO counters, so heartbeats and leases are
included) per owner frame, the owner's CPU ms per frame (/proc, the process's user+system
time over the window divided by the frames a probe received), the probes' frames/s; then
the failover times (kill -9 a follower: its members gone from the others' view and the
others fresh; kill -9 the owner: the others fresh under a new epoch), and with --sweep the
N at which a 3-node room saturates here (a probe's frames/s under 24 or cross-node p99
over 100 ms) -- a functional test on a shared 2-core machine, not a capacity figure.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import multiprocessing
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "cluster"))

from cluster_helpers import (  # noqa: E402
    SECRET,
    Member,
    NodeProcess,
    RedisServer,
    free_port,
    in_sync,
    start_nodes,
    wait_until,
)

from mien_loadtest.setup import Room, seed_store  # noqa: E402
from mien_loadtest.wire import _varint, counter_gaze, gaze_counter, mien_probe  # noqa: E402
from mien_protocol.codec import encode  # noqa: E402
from mien_protocol.messages import Fields, SnapshotRequest  # noqa: E402

PROBES = 6  # two per node (in the one-node run, all six there)
# every member connects from 127.0.0.1: lift the per-address cap (64 by default); and the
# room cap (255 by default) for the sweep
LIMITS = {"max_connections_per_client": "100000", "max_members_per_room": "2000"}
TICK_HZ = 30.0  # the members' sampling rate (Settings.tick_hz)
PROBE_SLOTS = 16  # the probes join first, so they hold the lowest slots (checked)


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def redis_counters(redis: RedisServer) -> tuple[int, int, int]:
    """(PUBLISH calls, bytes in, bytes out) so far."""
    stats = redis.command("INFO", "all")
    calls = inp = out = 0
    for line in str(stats).splitlines():
        if line.startswith("cmdstat_publish:"):
            calls = int(line.split("calls=")[1].split(",")[0])
        elif line.startswith("total_net_input_bytes:"):
            inp = int(line.split(":")[1])
        elif line.startswith("total_net_output_bytes:"):
            out = int(line.split(":")[1])
    return calls, inp, out


def _load_main(urls: list[str], tokens: list[str], stop: Any, ready: Any) -> None:
    """Load members: join, drive at 30 Hz, read frames without decoding them (headers
    only; pings, the server's read probes, answered). Raw sockets and one selectors loop,
    as mien_loadtest's bots: a websockets-library client costs several times the CPU, and
    on 2 cores that CPU is taken from the nodes measured."""
    import selectors
    import socket
    from urllib.parse import urlsplit

    from mien_loadtest.bots import _connect
    from mien_loadtest.wire import mien_update

    sel = selectors.DefaultSelector()
    socks: list[tuple[socket.socket, int, bytearray]] = []
    for i, (url, tok) in enumerate(zip(urls, tokens, strict=True)):
        u = urlsplit(url)
        cfg = {"host": u.hostname, "port": u.port, "path": "/ws", "target": "mien"}
        try:
            sock, slots, buf = _connect(cfg, {"token": tok})
        except (OSError, ConnectionError) as exc:
            print(f"load member {i}: {exc}", file=sys.stderr)
            continue
        socks.append((sock, slots[0] if slots else -1, buf))
        sel.register(sock, selectors.EVENT_READ, len(socks) - 1)
    ready.set()
    deadline = time.monotonic() + 600  # bounded, whatever happens to the bench
    next_tick = time.monotonic()
    k = 0
    while time.monotonic() < deadline and not (k % 30 == 0 and stop.is_set()):
        if time.monotonic() >= next_tick:
            k += 1
            next_tick += 1 / 30
            for j, (sock, slot, _) in enumerate(socks):
                if slot >= 0:
                    msg = mien_update(slot, Fields(gaze=counter_gaze(k + j)))
                    with contextlib.suppress(OSError):
                        sock.send(msg)  # latest wins: a full socket skips this tick
        for key, _ in sel.select(max(0.0, next_tick - time.monotonic())):
            sock, _, buf = socks[key.data]
            try:
                chunk = sock.recv(1 << 18)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                chunk = b""
            if not chunk:
                sel.unregister(sock)
                continue
            buf += chunk
            pos = 0
            while len(buf) - pos >= 2:
                n, head = buf[pos + 1] & 0x7F, 2
                if n == 126:
                    if len(buf) - pos < 4:
                        break
                    n, head = int.from_bytes(buf[pos + 2 : pos + 4], "big"), 4
                elif n == 127:
                    if len(buf) - pos < 10:
                        break
                    n, head = int.from_bytes(buf[pos + 2 : pos + 10], "big"), 10
                if len(buf) - pos < head + n:
                    break
                if buf[pos] & 0x0F == 0x9 and n < 126:  # a ping: answer, as RFC 6455 asks
                    body = bytes(buf[pos + head : pos + head + n])
                    with contextlib.suppress(OSError):
                        sock.send(bytes((0x8A, 0x80 | n, 0, 0, 0, 0)) + body)
                pos += head + n
            del buf[:pos]
    for sock, _, _ in socks:
        sock.close()


class Probe(Member):
    """A member that notes when each other probe's counter reached it. It reads frames as
    the load-test bots do (mien_loadtest.wire.mien_probe: the epoch, the seq and the
    probes' gaze, from the bytes), not by decoding every entry: six full decoders at
    30-60 frames a second took most of a core here, and a probe whose loop is behind
    reports its own queueing as the nodes' latency."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self.peers: list[Probe] = []
        self.samples: dict[str, list[float]] = {}
        self.counters: dict[int, int] = {}  # probe slot -> counter held
        self.held: dict[int, list[int]] = {}  # probe slot -> gaze codes (mien_probe)

    def note(self) -> None:
        now = time.monotonic()
        for p in self.peers:
            k = self.counter_of(p.avatar)
            sent = p.sent.get(k) if k is not None else None
            last = self.samples.setdefault(p.name, [])
            if sent is not None and getattr(self, "_last_" + p.name, None) != k:
                setattr(self, "_last_" + p.name, k)
                last.append(now - sent)

    def counter_of(self, avatar: str) -> int | None:
        for slot, a in self.roster.items():
            if a == avatar:
                return self.counters.get(slot)
        return None

    def holds(self, avatar: str) -> bool:
        return any(a == avatar and s in self.counters for s, a in self.roster.items())

    async def _read(self) -> None:
        assert self.ws is not None
        held, counters = self.held, self.counters
        try:
            async for raw in self.ws:
                now = time.monotonic()
                if isinstance(raw, str):
                    self._control(raw)
                    continue
                first = raw[0]
                if first == 0x01:  # a Snapshot
                    epoch, pos = _varint(raw, 1)
                    mien_probe(raw, PROBE_SLOTS, held)
                    counters.clear()
                    counters.update({s: gaze_counter(*g) for s, g in held.items()})
                    self.epoch, self.seq, self.synced = (
                        epoch,
                        int.from_bytes(raw[pos : pos + 2], "little"),
                        True,
                    )
                    self.snapshots.append((now, epoch))
                    continue
                if not first & 0x80 or not self.synced:
                    continue
                pos = 1 if first & 0x3F != 63 else _varint(raw, 1)[1]
                epoch, pos = _varint(raw, pos)
                seq = int.from_bytes(raw[pos : pos + 2], "little")
                if epoch != self.epoch:
                    self.stale += 1
                elif seq != (self.seq + 1) & 0xFFFF:
                    self.gaps += 1
                else:
                    self.seq = seq
                    self.frames.append(now)
                    for slot, k in mien_probe(raw, PROBE_SLOTS, held):
                        counters[slot] = k
                    self.note()
                    continue
                self.synced = False  # as a client does: ask for a Snapshot
                await self.ws.send(encode(SnapshotRequest(), self.version))
        except Exception:
            pass
        finally:
            if self.ws is not None and self.ws.close_code is not None:
                self.closed = self.ws.close_code
            elif self.closed is None:
                self.closed = -1


def pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] * 1000


async def measure(
    label: str, nodes: list[NodeProcess], room: Room, n: int, seconds: float, redis: Any
) -> dict[str, Any]:
    urls = [nodes[i % len(nodes)].url for i in range(n)]
    probes = [
        Probe(f"p{i}@{nodes[i % len(nodes)].name}", urls[i], room.tokens[i], room.avatars[i], 4)
        for i in range(PROBES)
    ]
    for p in probes:
        p.peers = [q for q in probes if q is not p]
        await p.start(timeout=30)
    if any(p.slot >= PROBE_SLOTS for p in probes):
        raise RuntimeError(f"a probe was seated at slot {max(p.slot for p in probes)}")
    # the load members in two processes (raw sockets, see _load_main)
    ctx = multiprocessing.get_context("spawn")
    rest_urls, rest_tokens = urls[PROBES:n], list(room.tokens[PROBES:n])
    ready = [ctx.Event() for _ in range(2)]
    stop = ctx.Event()
    loads = [
        ctx.Process(
            target=_load_main,
            args=(rest_urls[k::2], rest_tokens[k::2], stop, ready[k]),
            daemon=True,
        )
        for k in range(2)
    ]
    for load in loads:
        load.start()
    try:
        since = time.monotonic()
        await wait_until(lambda: in_sync(probes, since), 30)
        for ev in ready:  # the load members have joined
            if not await asyncio.to_thread(ev.wait, 180):
                raise RuntimeError(f"{label}: the load members did not join in 180 s")
        print(f"  {label}: {n} members joined in {time.monotonic() - since:.1f} s", flush=True)
        await asyncio.sleep(2.0)  # and settle
        for p in probes:
            p.samples.clear()
        owner = nodes[0]
        c0, r0 = cpu_s(owner.proc.pid), redis_counters(redis) if redis else (0, 0, 0)
        pids = {
            "nodes": [nd.proc.pid for nd in nodes],
            "load": [ld.pid for ld in loads if ld.pid is not None],
            "probes": [os.getpid()],
        }
        if redis:
            pids["redis"] = [redis.proc.pid]
        w0 = {k: sum(cpu_s(p) for p in v) for k, v in pids.items()}
        f0 = len(probes[0].frames)
        t0 = time.monotonic()
        await asyncio.sleep(seconds)
        t1 = time.monotonic()
        c1, r1 = cpu_s(owner.proc.pid), redis_counters(redis) if redis else (0, 0, 0)
        cores = {k: (sum(cpu_s(p) for p in v) - w0[k]) / (t1 - t0) for k, v in pids.items()}
        frames = max(1, len(probes[0].frames) - f0)
        same: list[float] = []
        cross: list[float] = []
        on_owner: list[float] = []  # both probes on the owner node: no Redis hop at all
        paths: dict[str, list[float]] = {}  # sender's role -> receiver's role, across nodes
        for p in probes:
            for q in p.peers:  # q sent, p received
                got = p.samples.get(q.name, [])
                (same if q.url == p.url else cross).extend(got)
                if q.url == p.url == owner.url:
                    on_owner.extend(got)
                elif q.url != p.url:
                    path = (
                        ("owner" if q.url == owner.url else "follower")
                        + " -> "
                        + ("owner" if p.url == owner.url else "follower")
                    )
                    paths.setdefault(path, []).extend(got)
        out = {
            "label": label,
            "n": n,
            "same_p50": pct(same, 0.5),
            "same_p99": pct(same, 0.99),
            "owner_p50": pct(on_owner, 0.5),
            "owner_p99": pct(on_owner, 0.99),
            "cross_p50": pct(cross, 0.5),
            "cross_p99": pct(cross, 0.99),
            "paths": {k: (pct(v, 0.5), pct(v, 0.99)) for k, v in sorted(paths.items())},
            "fps": min(p.rate(t0, t1) for p in probes),
            "owner_cpu_ms_per_frame": (c1 - c0) / frames * 1000,
            "publishes_per_frame": (r1[0] - r0[0]) / frames,
            "kb_in_per_frame": (r1[1] - r0[1]) / frames / 1000,
            "kb_out_per_frame": (r1[2] - r0[2]) / frames / 1000,
            "stale": sum(p.stale for p in probes),
            "cores": cores,
        }
        return out
    finally:
        await asyncio.gather(*(p.stop() for p in probes))
        stop.set()
        for load in loads:
            load.join(15)
            if load.is_alive():
                load.kill()


async def failover(nodes: list[NodeProcess], room: Room, redis: RedisServer) -> dict[str, float]:
    members = []
    for i in range(6):
        node = nodes[i % 3]
        members.append(await Member(f"f{i}", node.url, room.tokens[i], room.avatars[i]).start(30))
    out = {}
    try:
        since = time.monotonic()
        await wait_until(lambda: in_sync(members, since), 20)
        owner = str(redis.command("GET", f"mien:{{{room.id}}}:lease")).split()[0]
        follower = next(n for n in nodes if n.name != owner)
        rest = [m for m in members if m.url != follower.url]
        gone = [m for m in members if m.url == follower.url]
        follower.kill()
        t0 = time.monotonic()
        out["kill -9 follower"] = await wait_until(
            lambda: in_sync(rest, t0) and all(not m.holds(g.avatar) for m in rest for g in gone),
            15,
        )
        victim = next(n for n in nodes if n.name == owner)
        rest2 = [m for m in rest if m.url != victim.url]
        victim.kill()
        t0 = time.monotonic()
        out["kill -9 owner"] = await wait_until(lambda: in_sync(rest2, t0), 15)
    finally:
        await asyncio.gather(*(m.stop() for m in members))
    return out


def show(r: dict[str, Any]) -> None:
    print(
        f"  {r['label']:<26} N={r['n']:<4} latency same node p50/p99 "
        f"{r['same_p50']:6.1f}/{r['same_p99']:6.1f} ms (on the owner "
        f"{r['owner_p50']:6.1f}/{r['owner_p99']:6.1f}), across nodes "
        f"{r['cross_p50']:6.1f}/{r['cross_p99']:6.1f} ms; {r['fps']:5.1f} frames/s "
        f"({r['fps'] / TICK_HZ:.2f} a tick); "
        f"owner CPU {r['owner_cpu_ms_per_frame']:5.2f} ms/frame; Redis "
        f"{r['publishes_per_frame']:6.1f} publishes, {r['kb_in_per_frame']:6.2f} kB in, "
        f"{r['kb_out_per_frame']:6.2f} kB out per frame; stale frames {r['stale']}"
    )
    if r.get("paths"):
        print(
            "  "
            + " " * 26
            + " across nodes by path, p50/p99: "
            + "; ".join(f"{k} {a:.1f}/{b:.1f} ms" for k, (a, b) in r["paths"].items())
        )
    print(
        "  "
        + " " * 26
        + " CPU cores: "
        + ", ".join(f"{k} {v:.2f}" for k, v in r.get("cores", {}).items())
    )


@contextlib.contextmanager
def running(
    names: list[str], data: Path, redis_url: str, work: Path, **env: str
) -> Iterator[list[NodeProcess]]:
    """``start_nodes`` with the bench's limits, stopped on the way out."""
    nodes = start_nodes(names, data, redis_url, work, **LIMITS, **env)
    try:
        yield nodes
    finally:
        for nd in nodes:
            nd.stop()


async def pairs(
    k: int, rooms: list[Room], data: Path, work: Path, redis: RedisServer, n: int, seconds: float
) -> None:
    """The goal's comparison (cross-node p99 at most 5 ms over one node at N = 200), ``k``
    times: one node at the cluster's frame rate, then the same room size on 3 nodes, in
    alternation, so slow drifts of the machine fall on both rows alike. One node's own
    p99 moves 2-4 ms from run to run here: a single pair says little, their median more."""
    diffs = []
    for i in range(k):
        with running(["solo"], data, "", work, max_frame_hz=str(TICK_HZ)) as solo:
            one = await measure(f"pair {i + 1}, one node", solo, rooms[2 * i], n, seconds, None)
        with running(["a", "b", "c"], data, redis.url, work) as trio:
            three = await measure(
                f"pair {i + 1}, 3 nodes", trio, rooms[2 * i + 1], n, seconds, redis
            )
        d = three["cross_p99"] - one["same_p99"]
        diffs.append(d)
        paths = "; ".join(f"{p} {b:.1f}" for p, (_, b) in three["paths"].items())
        print(
            f"  pair {i + 1}: one node p99 {one['same_p99']:.1f} ms, across nodes p99 "
            f"{three['cross_p99']:.1f} ms ({paths}): {d:+.1f} ms; frames/s "
            f"{one['fps']:.1f} / {three['fps']:.1f}",
            flush=True,
        )
    within = sum(1 for d in diffs if d <= 5.0)
    print(
        f"across nodes minus one node, p99, N={n}: median {statistics.median(diffs):+.1f} ms "
        f"(runs {', '.join(f'{d:+.1f}' for d in diffs)}); {within} of {k} within +5 ms"
    )


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=30, help="members in the room")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--sweep", type=int, nargs="*", default=[], help="N values for saturation")
    ap.add_argument("--no-naive", action="store_true")
    ap.add_argument("--no-faults", action="store_true")
    ap.add_argument(
        "--no-rates",
        action="store_true",
        help="skip the two rows that swap frame rates (one node at the cluster's, three "
        "nodes at one node's)",
    )
    ap.add_argument(
        "--pairs",
        type=int,
        default=0,
        metavar="K",
        help="only the goal's comparison, K times in alternation: one node at the "
        "cluster's frame rate, then 3 nodes; prints each pair's p99 difference and "
        "their median",
    )
    args = ap.parse_args()
    if args.n < PROBES or any(n < PROBES for n in args.sweep):
        ap.error(f"N must be at least {PROBES} (the probes)")
    if not 0 <= args.pairs <= 20:
        ap.error("--pairs: 0..20")
    top = max([args.n, *args.sweep])
    with tempfile.TemporaryDirectory(prefix="mien-cluster-bench-") as tmp:
        work = Path(tmp)
        data = work / "data"
        runs = 4 + len(args.sweep)
        rooms = await seed_store(data, SECRET, runs + 2 + 2 * args.pairs, top, top, 1000)
        spare = rooms[runs:]  # the two frame-rate rows, then the pairs' rooms
        redis = RedisServer(free_port(), work).start()
        print(f"cluster bench: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
        results = []
        try:
            if args.pairs:
                await pairs(args.pairs, spare[2:], data, work, redis, args.n, args.seconds)
                return
            # one node at its default rate (up to 90 frames a second), then at the
            # cluster's (one frame a tick, MIEN_CLUSTER_FRAME_HZ unset: tick_hz)
            solos = [("one node", rooms[0], {})]
            if not args.no_rates:
                solos.append(
                    (f"one node, {TICK_HZ:.0f} frames/s", spare[0], {"max_frame_hz": str(TICK_HZ)})
                )
            for label, room, extra in solos:
                with running(["solo"], data, "", work, **extra) as nodes:
                    results.append(await measure(label, nodes, room, args.n, args.seconds, None))
            designs = [("owner", "3 nodes, owner design", rooms[1], {})]
            if not args.no_rates:
                designs.append(
                    ("owner", "3 nodes, up to 90 frames/s", spare[1], {"cluster_frame_hz": "90"})
                )
            if not args.no_naive:
                designs.append(("naive", "3 nodes, every node pubs", rooms[2], {}))
            for design, label, room, extra in designs:
                abc = ["a", "b", "c"]
                with running(abc, data, redis.url, work, cluster_design=design, **extra) as nodes:
                    results.append(await measure(label, nodes, room, args.n, args.seconds, redis))
            print("figures (one run):")
            for r in results:
                show(r)
            if not args.no_faults:
                with running(["a", "b", "c"], data, redis.url, work) as nodes:
                    times = await failover(nodes, rooms[3], redis)
                for what, s in times.items():
                    print(f"  failover, {what}: members in sync after {s:.2f} s")
            saturated = None
            for j, n in enumerate(args.sweep):
                with running(["a", "b", "c"], data, redis.url, work) as nodes:
                    r = await measure("3 nodes", nodes, rooms[4 + j], n, args.seconds, redis)
                show(r)
                if saturated is None and (r["fps"] < 24 or r["cross_p99"] > 100):
                    saturated = n
            if args.sweep:
                print(
                    "  saturation (functional test on this machine, not capacity): "
                    + (f"N={saturated}" if saturated else f"not reached up to N={args.sweep[-1]}")
                )
        finally:
            redis.stop()


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(main())
