"""The load test itself: start (or find) the server(s), make rooms, avatars and tokens, spread the
bots over worker processes, start them together, watch the servers' CPU and memory over the measured
window, and reduce what every worker saw into one result (see ``report`` for the fields). Several
servers (``--server URL1,URL2``): rooms (``--spread rooms``, each room on one node, round robin) or
each room's members (``--spread members``, round robin: for nodes that share rooms) go to the nodes
in turn. ``--taskset S:B`` (or ``--pin``) runs the server(s) on CPUs S and the bots on CPUs B.
Bounded: counts are capped (``LIMITS``), the run lasts its duration plus setup, and every child
process is killed on the way out."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlsplit

import psutil

from mien_loadtest import report, setup
from mien_loadtest.errors import LoadTestError
from mien_loadtest.wire import TARGETS

LIMITS = {"rooms": 64, "avatars": 2000, "clients": 4000, "duration": 300.0}
SCRIPTS = ("meeting", "continuous", "continuous-tracking")
LOOPBACK = {"127.0.0.1", "localhost", "::1"}


@dataclass
class Options:
    rooms: int = 1
    avatars: int = 10
    clients: int | None = None  # per room; default: one per avatar
    script: str = "meeting"
    duration: float = 10.0
    server: str | None = None  # http(s)://127.0.0.1:PORT (mien) or ws://... (peers)
    spawn: bool = False
    target: str = "mien"
    tick_hz: float = 30.0
    processes: int | None = None
    probes: int = 4
    recorders: int = 8  # receivers per room that note probe arrivals
    warmup: float | None = None
    seed: int = 1
    server_env: dict[str, str] = field(default_factory=dict)  # extra MIEN_* for --spawn
    server_args: list[str] = field(default_factory=list)  # extra ``mien serve`` options
    progress: bool = True
    spread: str = "rooms"  # several servers: "rooms" or "members" round robin
    taskset: str | None = None  # "SERVER_CPUS:BOT_CPUS", e.g. "0:1" or "0-1:2-7"
    pin: bool = False  # the same as taskset "<first CPU>:<the others>"
    # the bots' niceness (0..19): on a machine they share with the server, they yield it
    # the CPU when both are runnable, so what is measured is the server, not the turns
    # the scheduler gives each (docs/PERFORMANCE.md "A full-rate 1000-member room")
    bots_nice: int = 0
    nodes: int = 1  # with spawn: this many mien serve sharing one store and a Redis


SPREADS = ("rooms", "members")


def cpu_list(text: str) -> list[int]:
    """``0,2-3`` -> [0, 2, 3] (taskset's list form)."""
    out: set[int] = set()
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise LoadTestError(f"--taskset: {text!r} is not a CPU list such as 0 or 0,2-3")
        out.update(range(int(lo), int(hi or lo) + 1))
    return sorted(out)


def cpu_sets(opts: Options) -> tuple[list[int], list[int]] | None:
    """(server CPUs, bot CPUs) from --taskset or --pin, checked against the CPUs this
    process may use; None when neither is given."""
    mine = sorted(os.sched_getaffinity(0))
    if opts.pin and opts.taskset is None:
        if len(mine) < 2:
            raise LoadTestError("--pin needs at least 2 CPUs (this process may use 1)")
        return mine[:1], mine[1:]
    if opts.taskset is None:
        return None
    srv, sep, bots = opts.taskset.partition(":")
    if not sep:
        raise LoadTestError(f"--taskset {opts.taskset!r}: give SERVER_CPUS:BOT_CPUS, e.g. 0:1")
    s, b = cpu_list(srv), cpu_list(bots)
    bad = [c for c in s + b if c not in mine]
    if bad:
        raise LoadTestError(f"--taskset: CPU {bad[0]} is not one this process may use {mine}")
    return s, b


def servers(opts: Options) -> list[str]:
    return [u.strip() for u in (opts.server or "").split(",") if u.strip()]


def pin_process(pid: int, cpus: list[int]) -> None:
    """Every thread of ``pid`` onto ``cpus`` (sched_setaffinity is per thread on Linux)."""
    try:
        tids = [t.id for t in psutil.Process(pid).threads()]
    except psutil.Error:
        tids = [pid]
    for tid in tids:
        with contextlib.suppress(ProcessLookupError):
            os.sched_setaffinity(tid, cpus)


def check(opts: Options) -> None:
    """Refuse what the load test will not do (LoadTestError says why)."""
    if opts.spawn == (opts.server is not None):
        raise LoadTestError("give exactly one of --server URL and --spawn")
    if opts.target not in TARGETS:
        raise LoadTestError(f"--target must be one of {', '.join(TARGETS)}")
    if opts.spawn and opts.target != "mien":
        raise LoadTestError("--spawn starts mien; start a peer yourself and pass --server")
    if opts.script not in SCRIPTS:
        raise LoadTestError(f"--script must be one of {', '.join(SCRIPTS)}")
    clients = opts.clients if opts.clients is not None else opts.avatars
    for name, value, low in (
        ("rooms", opts.rooms, 1),
        ("avatars", opts.avatars, 1),
        ("clients", clients * opts.rooms, 1),
        ("duration", opts.duration, 2.0),
    ):
        if not low <= value <= LIMITS[name]:
            raise LoadTestError(f"--{name}: {value} is outside {low}..{LIMITS[name]:g}")
    if opts.spread not in SPREADS:
        raise LoadTestError(f"--spread must be one of {', '.join(SPREADS)}")
    urls = servers(opts)
    if opts.server is not None and not urls:
        raise LoadTestError("--server: give at least one URL")
    for url in urls:
        u = urlsplit(url)
        if u.scheme not in ("http", "https", "ws", "wss") or not u.hostname:
            raise LoadTestError(f"--server {url!r} is not an http:// or ws:// URL")
        if u.hostname not in LOOPBACK:
            raise LoadTestError(
                f"mien loadtest only loads servers on this machine (127.0.0.1); "
                f"refusing {u.hostname!r}"
            )
    if len(set(urls)) < len(urls):
        raise LoadTestError("--server: a URL is given twice")
    if opts.nodes != 1:
        if not opts.spawn:
            raise LoadTestError("--nodes is for --spawn (give several --server URLs instead)")
        if not 1 <= opts.nodes <= 8:
            raise LoadTestError(f"--nodes: {opts.nodes} is outside 1..8")
        if shutil.which("redis-server") is None:
            raise LoadTestError("--nodes needs redis-server (apt-get install redis-server)")
    k = max(len(urls), opts.nodes)
    if k > 1 and opts.spread == "rooms" and opts.rooms < k:
        raise LoadTestError(
            f"--spread rooms puts each room on one of the {k} servers: give "
            f"--rooms {k} or more, or --spread members for servers that share rooms"
        )
    if not 0 <= opts.bots_nice <= 19:
        raise LoadTestError(f"--bots-nice: {opts.bots_nice} is outside 0..19")
    cpu_sets(opts)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@contextlib.contextmanager
def spawn_server(
    env_extra: dict[str, str],
    data_dir: Path,
    secret: str,
    args: list[str] | None = None,
    cpus: list[int] | None = None,
    log_name: str = "server.log",
) -> Iterator[tuple[int, int]]:
    """``mien serve`` on a free port with a temporary data dir; yields (port, pid)."""
    port = _free_port()
    env = dict(
        os.environ,
        MIEN_SECRET=secret,
        MIEN_MAX_CONNECTIONS_PER_CLIENT="100000",
        MIEN_MAX_MEMBERS_PER_ROOM="5000",
        PYTHONUNBUFFERED="1",
    )
    env.update(env_extra)
    cmd = [
        sys.executable,
        "-m",
        "mien_cli",
        "serve",
        "--port",
        str(port),
        "--data",
        str(data_dir),
        *(args or []),
    ]
    log = open(data_dir / log_name, "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    if cpus is not None:  # before it starts any thread: they inherit it
        os.sched_setaffinity(proc.pid, cpus)
    try:
        deadline = time.monotonic() + 90  # its imports take long on a busy machine
        while True:
            if proc.poll() is not None:
                raise LoadTestError(
                    f"mien serve exited ({proc.returncode}): "
                    + (data_dir / log_name).read_text()[-400:]
                )
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
                break
            if time.monotonic() > deadline:
                raise LoadTestError("mien serve did not start within 90 s")
            time.sleep(0.1)
        yield port, proc.pid
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def server_pid(port: int, tries: int = 30) -> int | None:
    """The pid listening on 127.0.0.1:port, if this user may see it. Tried again (every
    0.1 s) while nothing listens there yet (a peer prints its port once bound, before it
    listens: on a busy machine the scan came first, and two clean-clone runs got no
    server CPU for the batching peer), while the scan fails as a whole (a process ended
    during it) and while the socket comes back without its owner's pid."""
    for _ in range(tries):
        try:
            found: list[int | None] = [
                c.pid
                for c in psutil.net_connections(kind="tcp")
                if c.laddr and c.laddr.port == port and c.status == psutil.CONN_LISTEN
            ]
        except psutil.Error:
            found = [None]
        pid = next((p for p in found if p is not None), None)
        if pid is not None:
            return pid
        time.sleep(0.1)
    return None


@contextlib.contextmanager
def spawn_redis(work: Path) -> Iterator[str]:
    """A redis-server of the run's own on a free port, no persistence; yields its URL."""
    port = _free_port()
    log = open(work / "redis.log", "w")  # noqa: SIM115 - closed below
    args = ["redis-server", "--port", str(port), "--bind", "127.0.0.1", "--save", ""]
    args += ["--appendonly", "no", "--dir", str(work)]
    proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 10
        while True:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                raise LoadTestError(
                    "redis-server did not start: " + (work / "redis.log").read_text()[-300:]
                )
            time.sleep(0.05)
        yield f"redis://127.0.0.1:{port}/0"
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


@dataclass
class WorkerProc:
    proc: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)
    progress: int = 0
    visible: dict[int, int] = field(default_factory=dict)  # room -> avatars its bots see
    quiet: list[int] = field(default_factory=list)  # bytes read per quarter second, latest last
    ready: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    result: dict[str, Any] | None = None

    def start_reader(self) -> None:
        def read() -> None:
            assert self.proc.stdout is not None
            for line in self.proc.stdout:
                if line.startswith("READY"):
                    self.ready.set()
                elif line.startswith("P "):
                    self.progress = int(line.split()[1])
                elif line.startswith("Q "):
                    self.quiet = [*self.quiet[-3:], int(line.split()[1])]
                elif line.startswith("V "):
                    room, n = (int(x) for x in line.split()[1:3])
                    self.visible[room] = max(n, self.visible.get(room, 0))
                elif line.startswith("RESULT "):
                    self.result = json.loads(line[7:])
                else:
                    self.lines.append(line)
            self.ready.set()
            self.done.set()

        threading.Thread(target=read, daemon=True).start()

    def send(self, line: str) -> None:
        stdin: IO[str] | None = self.proc.stdin
        assert stdin is not None
        stdin.write(line + "\n")
        stdin.flush()


def _start_worker(cfg: dict[str, Any], cpus: list[int] | None = None, nice: int = 0) -> WorkerProc:
    proc = subprocess.Popen(
        [sys.executable, "-m", "mien_loadtest.bots"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    if cpus is not None:  # before it reads its configuration and starts threads
        os.sched_setaffinity(proc.pid, cpus)
    if nice:
        os.setpriority(os.PRIO_PROCESS, proc.pid, os.getpriority(os.PRIO_PROCESS, 0) + nice)
    w = WorkerProc(proc)
    w.start_reader()
    w.send(json.dumps(cfg))
    return w


def node_of(opts: Options, room: int, client: int, nodes: int) -> int:
    """Which of ``nodes`` servers a room's client connects to (round robin)."""
    return (room if opts.spread == "rooms" else client) % nodes


def plan(
    opts: Options, rooms: list[setup.Room] | None, processes: int, ports: list[int] | None = None
) -> list[list[dict[str, Any]]]:
    """Bot specs per worker. Worker 0 holds every room's probe bots and recording bots
    (the receivers that note probe arrivals) and joins first, so the probes' avatars get a
    room's lowest slots (0..probes-1). With several servers (``ports``) each spec names
    its node and port."""
    clients = opts.clients if opts.clients is not None else opts.avatars
    per: list[list[dict[str, Any]]] = [[] for _ in range(processes)]
    parts = setup.split(opts.avatars, clients)
    rest = 0
    for r in range(opts.rooms):
        for c, avatars in enumerate(parts):
            spec: dict[str, Any] = {
                "room": r,
                "record": c < opts.recorders,
                "seeds": [opts.seed * 100003 + r * 4099 + i for i in avatars],
                "probes": [i if i < opts.probes else -1 for i in avatars],
            }
            if ports is not None and len(ports) > 1:
                spec["node"] = node_of(opts, r, c, len(ports))
                spec["port"] = ports[spec["node"]]
            if rooms is not None:
                spec["token"] = rooms[r].tokens[c]
            else:
                spec["slots"] = avatars  # peers: the slot is the avatar's index
            if any(i < opts.probes for i in avatars) or spec["record"]:
                # the probes' senders and receivers share a light process of their own,
                # so a latency reading is the server's, not a loaded bot loop's
                per[0].append(spec)
            else:
                per[1 + rest % (processes - 1) if processes > 1 else 0].append(spec)
                rest += 1
    return per


QUIET_BYTES = 64 * 1024  # a bot process reading less per quarter second: setup is done


def _wait_announced(workers: list[WorkerProc], opts: Options, limit: float) -> None:
    """Until every room shows all its avatars to its recording bots: the server announces
    a burst of joins over seconds (presence traffic is paced), and the figures are for
    rooms whose members are all there ("once joined")."""
    deadline = time.monotonic() + limit
    while True:
        seen = [max((w.visible.get(r, 0) for w in workers), default=0) for r in range(opts.rooms)]
        # and until the joins' traffic (Rosters to every newcomer, the updates to everyone)
        # has drained: two quiet quarter-seconds in every bot process
        quiet = all(len(w.quiet) >= 2 and max(w.quiet[-2:]) < QUIET_BYTES for w in workers)
        if min(seen) >= opts.avatars and quiet:
            return
        if time.monotonic() > deadline:
            raise LoadTestError(
                f"the rooms show {min(seen)} of {opts.avatars} avatars after {limit:.0f} s"
                + ("" if quiet else " and the joins' traffic has not drained")
            )
        if opts.progress:
            sys.stderr.write(
                f"\rwaiting for the joins to be announced: {min(seen)}/{opts.avatars}"
                + ("" if quiet else ", and their traffic to drain")
            )
            sys.stderr.flush()
        time.sleep(0.1)


def run(opts: Options) -> dict[str, Any]:
    """Run the load test; returns the result document."""
    check(opts)
    tmp = Path(tempfile.mkdtemp(prefix="mien-loadtest-"))
    try:
        return _run(opts, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _run(opts: Options, tmp: Path) -> dict[str, Any]:
    clients = opts.clients if opts.clients is not None else opts.avatars
    total_clients = clients * opts.rooms
    processes = opts.processes or max(2, min(8, math.ceil(total_clients / 150)))
    processes = min(processes, total_clients)
    pinned = cpu_sets(opts)
    srv_cpus, bot_cpus = pinned if pinned is not None else (None, None)
    started = time.time()
    with contextlib.ExitStack() as stack:
        urls: list[str] = []
        if opts.spawn:
            secret = secrets.token_urlsafe(32)
            rooms: list[setup.Room] | None = asyncio.run(
                setup.seed_store(tmp, secret, opts.rooms, opts.avatars, clients, 5000)
            )
            # a connection driving k avatars sends k times the one-avatar rate
            per_conn = math.ceil(opts.avatars / clients)
            env = {
                "MIEN_RATE_PER_S": str(90 * per_conn),
                "MIEN_RATE_BURST": str(120 * per_conn),
                **opts.server_env,
            }
            if opts.nodes > 1:  # nodes sharing the store, the secret and a Redis (issue 13)
                env["MIEN_REDIS_URL"] = stack.enter_context(spawn_redis(tmp))
            ports = []
            pids: list[int | None] = []
            for i in range(opts.nodes):
                if opts.nodes > 1:
                    env["MIEN_NODE_NAME"] = f"load{i}"
                port, pid = stack.enter_context(
                    spawn_server(
                        dict(env), tmp, secret, opts.server_args, srv_cpus, f"server{i}.log"
                    )
                )
                ports.append(port)
                pids.append(pid)
            host, path = "127.0.0.1", "/ws"
            urls = [f"http://127.0.0.1:{p}" for p in ports]
        else:
            urls = servers(opts)
            parts = [urlsplit(u) for u in urls]
            host = parts[0].hostname or "127.0.0.1"
            ports = [u.port or 80 for u in parts]
            if opts.target == "mien":
                # --spread members: nodes that share rooms, all set up through the first;
                # --spread rooms: room r on node r mod k, set up through that node
                bases = [f"http://{host}:{p}" for p in ports]
                rooms = asyncio.run(
                    setup.via_rest(
                        bases[:1] if opts.spread == "members" else bases,
                        opts.rooms,
                        opts.avatars,
                        clients,
                    )
                )
                path = "/ws"
            else:
                rooms = None
                path = parts[0].path or "/ws"
            pids = [server_pid(p) for p in ports]
            if srv_cpus is not None:
                for p in pids:
                    if p is not None:
                        before = sorted(os.sched_getaffinity(p))
                        pin_process(p, srv_cpus)
                        stack.callback(pin_process, p, before)
        setup_s = time.time() - started
        specs = plan(opts, rooms, processes, ports)
        warmup = opts.warmup if opts.warmup is not None else min(3.0, max(1.0, opts.duration / 5))
        base_cfg = {
            "target": opts.target,
            "host": host,
            "port": ports[0],
            "path": path,
            "script": opts.script,
            "tick_hz": opts.tick_hz,
            "probes": opts.probes,
            "measure_from": warmup,
            "measure_to": opts.duration - 0.3,
            "stop_after": opts.duration,
        }
        workers: list[WorkerProc] = []

        def kill_all() -> None:
            for w in workers:
                if w.proc.poll() is None:
                    w.proc.kill()
                    w.proc.wait()

        stack.callback(kill_all)
        # a burst of N joins moves O(N²) Roster bytes (each newcomer gets the whole room:
        # ~130 B an avatar in v5, its manifest's URL; ~1 kB in v4, every asset URL),
        # announced paced (room.ROSTER_BYTES_PER_S)
        limit = 60 + 0.15 * total_clients
        for i, bots in enumerate(specs):
            if not bots:
                continue
            w = _start_worker(
                {**base_cfg, "bots": bots, "seed": opts.seed + i}, bot_cpus, opts.bots_nice
            )
            workers.append(w)
            # the probes first: they get the lowest slots
            if i == 0 and not w.ready.wait(limit):
                raise LoadTestError("the bots did not join in time")
        for w in workers:
            if not w.ready.wait(limit):
                raise LoadTestError("the bots did not join in time")
        for w in workers:
            if w.proc.poll() is not None and w.result is None:
                raise LoadTestError("a bot process failed: " + "".join(w.lines)[-400:])
        if opts.target == "mien" and opts.recorders > 0:
            _wait_announced(workers, opts, limit)
        joined_s = time.time() - started - setup_s
        # a server not found before the joins surely listens now
        pids = [
            p if p is not None else server_pid(port, 5) for p, port in zip(pids, ports, strict=True)
        ]
        procs: list[psutil.Process | None] = []
        for p in pids:
            try:
                procs.append(psutil.Process(p) if p else None)
            except psutil.Error:
                procs.append(None)
        go = time.time() + 0.3
        for w in workers:
            w.send(f"GO {go}")
        samples = _watch(procs, urls, workers, go, warmup, opts.duration - 0.3, opts)
        for w in workers:
            w.done.wait(30)
        results = [w.result for w in workers]
        if any(r is None for r in results):
            raise LoadTestError("a bot process gave no result: " + "".join(workers[0].lines)[-400:])
    doc = report.reduce(
        opts=asdict(opts),
        results=[r for r in results if r is not None],
        window=(opts.duration - 0.3 - warmup),
        server=samples,
        avatars=opts.avatars,
        rooms=opts.rooms,
        clients_per_room=clients,
        tick_hz=opts.tick_hz,
        probes=opts.probes,
    )
    doc["setup_s"] = round(setup_s, 2)
    doc["join_s"] = round(joined_s, 2)
    doc["processes"] = len(workers)
    return doc


def _watch(
    servers: list[psutil.Process | None],
    urls: list[str],
    workers: list[WorkerProc],
    go: float,
    m0: float,
    m1: float,
    opts: Options,
) -> dict[str, Any]:
    """Sample the server(s) over the run: CPU over the measured window, RSS throughout
    (summed over the nodes); draw the progress bar meanwhile."""
    live = [s for s in servers if s is not None]
    out: dict[str, Any] = {"pid": live[0].pid if live else None}
    cpu0: list[tuple[float, float] | None] = [None] * len(servers)
    cpu1: list[tuple[float, float] | None] = [None] * len(servers)
    rss: list[int] = []
    t_m0, t_m1, end = go + m0, go + m1, go + opts.duration
    while True:
        now = time.time()
        total = 0
        for i, server in enumerate(servers):
            if server is None:
                continue
            with contextlib.suppress(psutil.Error):
                total += server.memory_info().rss
                if cpu0[i] is None and now >= t_m0:
                    cpu0[i] = (now, sum(server.cpu_times()[:2]))
                if cpu1[i] is None and now >= t_m1:
                    cpu1[i] = (now, sum(server.cpu_times()[:2]))
        if live:
            rss.append(total)
        if opts.progress:
            _bar(now - go, opts.duration, sum(w.progress for w in workers))
        if now >= end or all(w.done.is_set() for w in workers):
            break
        time.sleep(min(0.25, max(0.01, min(t for t in (t_m0, t_m1, end) if t > now) - now)))
    if opts.progress:
        sys.stderr.write("\n")
    # the bots may all be done before this loop woke at the window's end (a loaded
    # machine): the window then ends now, not never
    for i, server in enumerate(servers):
        if server is not None and cpu0[i] is not None and cpu1[i] is None:
            with contextlib.suppress(psutil.Error):
                cpu1[i] = (time.time(), sum(server.cpu_times()[:2]))
    nodes: list[dict[str, Any]] = []
    for i, server in enumerate(servers):
        a, b = cpu0[i], cpu1[i]
        node: dict[str, Any] = {"url": urls[i] if i < len(urls) else None}
        node["pid"] = server.pid if server else None
        if a and b:
            node["cpu_s"] = b[1] - a[1]
            node["cpu_window_s"] = b[0] - a[0]
        if server is not None:
            with contextlib.suppress(psutil.Error, OSError):
                node["cpus"] = sorted(os.sched_getaffinity(server.pid))
        nodes.append(node)
    timed = [n for n in nodes if "cpu_s" in n]
    if timed:
        out["cpu_s"] = sum(n["cpu_s"] for n in timed)
        out["cpu_window_s"] = timed[0]["cpu_window_s"]
    out["nodes"] = nodes
    out["cpus"] = sorted({c for n in nodes for c in n.get("cpus", [])}) or None
    if rss:
        out["rss_start"] = rss[0]
        out["rss_peak"] = max(rss)
        out["rss_end"] = rss[-1]
    with contextlib.suppress(OSError):
        out["load_average"] = list(os.getloadavg())
    return out


def _bar(t: float, total: float, messages: int) -> None:
    frac = max(0.0, min(1.0, t / total))
    n = int(frac * 30)
    sys.stderr.write(
        f"\r[{'=' * n}{'>' if n < 30 else ''}{' ' * (29 - n)}] "
        f"{max(0.0, t):5.1f}/{total:.0f} s  {messages} messages received"
    )
    sys.stderr.flush()
