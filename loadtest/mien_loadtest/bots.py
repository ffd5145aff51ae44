"""One load-test worker process: many bot connections on raw non-blocking sockets and one
``selectors`` loop (no asyncio, no websockets library: the client side must stay cheap so
that it does not cap what is measured). Each bot drives its avatars from a script
(``mien_client.scripts``), sends only what changed, and reads every message the server
sends, counting updates from headers only; probe avatars carry a counter in their gaze,
and a few receivers note when each counter arrives (for latency and staleness). Every
receiver counts the frames it reads in the measured window (messages that hold state)
and the largest gap between two of them, the window's edges included, so a receiver
that gets nothing shows the whole window as its gap.

Run by the runner as ``python -m mien_loadtest.bots``: one JSON line of
configuration on stdin, then ``READY`` on stdout once every bot has joined; ``GO <t>`` on
stdin starts the scripts (``t`` on the shared wall clock); ``P <messages>`` lines report
progress; the last line is ``RESULT <json>``."""

from __future__ import annotations

import contextlib
import heapq
import itertools
import json
import os
import random
import selectors
import socket
import sys
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

from mien_client.scripts import Event, continuous, meeting
from mien_loadtest import tcpinfo
from mien_loadtest.wire import (
    TARGET,
    Ws13State,
    client_frame,
    counter_gaze,
    mien_update,
    naive_update,
)
from mien_protocol.codec import PROTOCOL_VERSION, encode_control
from mien_protocol.messages import Fields, Hello

JOINERS = 16  # handshakes in flight per worker
OUT_LIMIT = 16 * 1024  # a bot whose unsent bytes pass this skips updates (latest wins)
RECV_CHUNK = 1 << 18


@dataclass
class Avatar:
    slot: int
    events: Iterator[Event | Wired]
    offset: float  # this avatar's phase: script time 0 is GO + offset
    probe: int = -1  # probe index in its room, or -1
    k: int = 0  # probe counter
    ws13: Ws13State = field(default_factory=Ws13State)


@dataclass
class Bot:
    sock: socket.socket
    room: int
    record: bool  # note probe arrivals
    node: int = 0  # which server (of --server URL1,URL2,...) it is connected to
    held: dict[int, list[int]] = field(default_factory=dict)  # probe slot -> gaze codes
    members: set[int] = field(default_factory=set)  # slots its room has announced
    avatars: list[Avatar] = field(default_factory=list)
    rx: bytearray = field(default_factory=bytearray)
    out: bytearray = field(default_factory=bytearray)
    tcp0: tcpinfo.TcpCounts | None = None
    tcp1: tcpinfo.TcpCounts | None = None
    alive: bool = True
    updates: int = 0  # avatar updates read in the measured window
    frames: int = 0  # messages holding state, read in the measured window
    last_frame: float = 0.0  # when the latest of them was read (the window's start before)
    max_gap: float = 0.0  # the largest gap between frames (s), the window's edges included


# Every sinusoid of the continuous scripts repeats each REPLAY_S (each of their frequencies
# times 20 s is a whole number), and their saccades land at random: a bot encodes the
# first REPLAY_S of each avatar's script before the run and replays those bytes, period
# after period, instead of stepping the script and encoding each update as it goes
# (6.4 + 4.3 us an update measured: 0.32 of a core for 30,000 updates a second, the
# bots' share of a 2-core machine that the server needs). The stream a server sees is
# the script's own, every field changing every tick; only the saccades repeat.
REPLAY_S = 20.0
REPLAYED = ("continuous", "continuous-tracking")


@dataclass(slots=True)
class Wired:
    """A script event already encoded for the wire (``Worker.replay``)."""

    t: float
    data: bytes


def _script(name: str, seed: int, tick_hz: float) -> Iterator[Event]:
    if name == "meeting":
        return meeting(seed)
    if name == "continuous":
        return continuous(seed, tick_hz=tick_hz)
    if name == "continuous-tracking":
        return continuous(seed, tick_hz=tick_hz, tracking_only=True)
    raise ValueError(f"unknown script {name!r}")


def _read_frame(sock: socket.socket, buf: bytearray) -> tuple[int, bytes]:
    """Blocking: the next whole server frame (opcode, payload) during setup."""
    while True:
        if len(buf) >= 2:
            n = buf[1] & 0x7F
            head = 2
            if n == 126:
                head = 4
                if len(buf) >= 4:
                    n = int.from_bytes(buf[2:4], "big")
            elif n == 127:
                head = 10
                if len(buf) >= 10:
                    n = int.from_bytes(buf[2:10], "big")
            if len(buf) >= head and len(buf) >= head + n:
                op = buf[0] & 0x0F
                payload = bytes(buf[head : head + n])
                del buf[: head + n]
                return op, payload
        chunk = sock.recv(RECV_CHUNK)
        if not chunk:
            raise ConnectionError("closed during setup")
        buf += chunk


def _connect(
    cfg: dict[str, Any], spec: dict[str, Any]
) -> tuple[socket.socket, list[int], bytearray]:
    """Open one bot's websocket; for mien, Hello and Roster too. Returns the socket, its
    driven slots and whatever was read past the setup messages."""
    host, port = cfg["host"], spec.get("port", cfg["port"])
    sock = socket.create_connection((host, port), timeout=30)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    path = cfg["path"] + (f"?token={spec['token']}" if spec.get("token") else "")
    req = (
        f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
        "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        "Sec-WebSocket-Version: 13\r\n\r\n"
    )
    sock.sendall(req.encode())
    buf = bytearray()
    while b"\r\n\r\n" not in buf:
        chunk = sock.recv(4096)
        if not chunk:
            raise ConnectionError("closed during the handshake")
        buf += chunk
    head, _, rest = bytes(buf).partition(b"\r\n\r\n")
    if not head.startswith(b"HTTP/1.1 101"):
        raise ConnectionError(head.split(b"\r\n")[0].decode("latin-1"))
    buf = bytearray(rest)
    slots: list[int] = list(spec.get("slots", []))
    if cfg["target"] == "mien":
        # v5 (the default): Roster members name manifests, ~130 B an entry, not ~1 kB
        hello = encode_control(Hello(int(spec.get("version", PROTOCOL_VERSION)), spec["token"]))
        sock.sendall(client_frame(hello.encode(), text=True))
        got_snapshot = False
        while not got_snapshot:
            op, payload = _read_frame(sock, buf)
            if op == 0x1:
                if payload.startswith(b'{"type":"error"'):
                    err = json.loads(payload)
                    raise ConnectionError(f"refused: {err.get('code')} {err.get('reason')}")
                at = payload.rfind(b'"driven":[')  # a Roster can be large: read only this
                if at >= 0 and not slots:
                    end = payload.index(b"]", at)
                    slots = json.loads(payload[at + 9 : end + 1])
            elif op == 0x2 and payload[:1] == b"\x01":
                got_snapshot = True
            elif op == 0x9:  # a ping (the server's read probe): answer, as RFC 6455 asks
                sock.sendall(bytes((0x8A, 0x80 | len(payload), 0, 0, 0, 0)) + payload)
            elif op == 0x8:
                code = int.from_bytes(payload[:2], "big") if len(payload) >= 2 else 1005
                raise ConnectionError(f"closed {code} {payload[2:].decode(errors='replace')}")
    sock.setblocking(False)
    return sock, slots, buf


class Worker:
    def __init__(self, cfg: dict[str, Any]) -> None:
        self.cfg = cfg
        self.target = TARGET[cfg["target"]]
        self.probes = int(cfg.get("probes", 4))
        self.bots: list[Bot] = []
        self.sel = selectors.DefaultSelector()
        self.errors: dict[str, int] = {}
        self.stats = {
            "messages": 0,
            "ws_bytes": 0,
            "updates": 0,
            "sent_messages": 0,
            "sent_ws_bytes": 0,
            "client_skipped": 0,
        }
        self.total_messages = 0
        self.rx_bytes = 0  # bytes read, for the runner's "has the room gone quiet" check
        # one buffer every recv reads into: a fresh RECV_CHUNK bytes object a recv is
        # malloc's mmap and munmap each time (it is past the mmap threshold)
        self.rbuf = bytearray(RECV_CHUNK)
        self.rview = memoryview(self.rbuf)
        self.rnd = random.Random(cfg.get("seed", 0))
        self.sent_log: list[tuple[int, int, int, float]] = []  # room, probe, k, t
        self.recv_log: list[tuple[int, int, int, float]] = []  # room, slot, k, t
        self.cpu0 = 0.0
        self.cpu_s = 0.0  # this process's user + system CPU over the measured window

    def error(self, what: str) -> None:
        self.errors[what] = self.errors.get(what, 0) + 1

    def drain(self, timeout: float = 0.0) -> None:
        """Read (and count nothing of) whatever has arrived, so no bot stalls the server
        while the others are still joining."""
        for key, _ in self.sel.select(timeout):
            self.receive(key.data, time.time(), False)
            self.flush_out(key.data)

    def wait_for_go(self) -> float:
        """Keep reading the sockets until the runner's ``GO <t>`` line arrives."""
        self.sel.register(sys.stdin, selectors.EVENT_READ, None)
        told: dict[int, int] = {}
        next_quiet = time.monotonic() + 0.25
        try:
            while True:
                if time.monotonic() >= next_quiet:  # bytes read in the last quarter second
                    next_quiet += 0.25
                    print(f"Q {self.rx_bytes}", flush=True)
                    self.rx_bytes = 0
                # how many avatars each room shows its recording bots (the runner waits for
                # all of them: a burst of joins is announced over a few seconds)
                for bot in self.bots:
                    if bot.record and told.get(bot.room, -1) < len(bot.members):
                        told[bot.room] = len(bot.members)
                        print(f"V {bot.room} {len(bot.members)}", flush=True)
                for key, _ in self.sel.select(0.05):
                    if key.data is None:
                        line = sys.stdin.readline()
                        if not line.startswith("GO "):
                            raise SystemExit(1)
                        return float(line.split()[1])
                    self.receive(key.data, time.time(), False)
                    self.flush_out(key.data)
        finally:
            self.sel.unregister(sys.stdin)

    def setup(self) -> None:
        """Join every bot: probe bots one by one first (so they get a room's lowest
        slots), the others JOINERS at a time, reading the joined ones meanwhile."""
        specs = self.cfg["bots"]
        first = [s for s in specs if any(p >= 0 for p in s.get("probes", []))]
        rest = [s for s in specs if s not in first]
        for spec in first:
            self.drain()
            self._joined(spec, self._try_connect(spec))
        with ThreadPoolExecutor(JOINERS) as pool:
            futures = {pool.submit(self._try_connect, spec): spec for spec in rest}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=0.02, return_when=FIRST_COMPLETED)
                for f in done:
                    self._joined(futures[f], f.result())
                self.drain()

    def _try_connect(
        self, spec: dict[str, Any]
    ) -> tuple[socket.socket, list[int], bytearray] | str:
        try:
            return _connect(self.cfg, spec)
        except (OSError, ConnectionError) as e:
            return f"connect: {e}"[:120]

    def _joined(
        self, spec: dict[str, Any], got: tuple[socket.socket, list[int], bytearray] | str
    ) -> None:
        if isinstance(got, str):
            self.error(got)
            return
        rnd = self.rnd
        hz = float(self.cfg["tick_hz"])
        sock, slots, rest = got
        bot = Bot(sock, spec["room"], bool(spec.get("record")), int(spec.get("node", 0)), rx=rest)
        probe_ids = spec.get("probes", [])
        for i, slot in enumerate(slots):
            seed = spec["seeds"][i] if i < len(spec.get("seeds", [])) else rnd.randrange(1 << 30)
            script = _script(self.cfg["script"], seed, hz)
            av = Avatar(
                slot, script, rnd.uniform(0.0, 1.0 / hz), probe_ids[i] if i < len(probe_ids) else -1
            )
            if self.cfg["script"] in REPLAYED and av.probe < 0:  # (a probe's gaze counts)
                av.events = self.replay(av, script, hz)
            bot.avatars.append(av)
        self.bots.append(bot)
        self.sel.register(sock, selectors.EVENT_READ, bot)
        # what came after the Snapshot during setup (a read probe's ping, say) is answered
        # now: the server may send nothing more until it is
        self.parse(bot, time.time(), False)
        self.flush_out(bot)

    # -- sending ------------------------------------------------------------------------

    def encode(self, av: Avatar, fields: Fields) -> bytes:
        t = self.cfg["target"]
        if t == "mien":
            return mien_update(av.slot, fields)
        if t == "naive":
            return naive_update(av.slot, fields)
        return av.ws13.message(av.slot, fields)

    def replay(self, av: Avatar, events: Iterator[Event], hz: float) -> Iterator[Event | Wired]:
        """The first REPLAY_S of ``av``'s script encoded now, in order (so a stateful
        encoder sees what it would live), then those bytes again, every REPLAY_S later.
        The first event (it carries the gaze speed) goes once."""
        per = REPLAY_S * hz
        if abs(per - round(per)) > 1e-6:  # no whole number of ticks: encoded live
            return events
        first = next(events)
        head = Wired(first.t, self.encode(av, first.fields))
        cycle = []
        for _ in range(round(per)):
            ev = next(events)
            cycle.append((ev.t, self.encode(av, ev.fields)))

        def wired() -> Iterator[Event | Wired]:
            yield head
            for k in itertools.count():
                base = k * REPLAY_S
                for t, data in cycle:
                    yield Wired(base + t, data)

        return wired()

    def flush_out(self, bot: Bot) -> None:
        if not bot.out or not bot.alive:
            return
        try:
            n = bot.sock.send(bot.out)
        except BlockingIOError:
            return
        except OSError as e:
            self.lost(bot, f"send: {e.strerror}")
            return
        del bot.out[:n]

    def lost(self, bot: Bot, why: str) -> None:
        if bot.alive:
            bot.alive = False
            self.error(why)
            with contextlib.suppress(KeyError, ValueError):
                self.sel.unregister(bot.sock)

    # -- receiving ----------------------------------------------------------------------

    def receive(self, bot: Bot, now: float, measuring: bool) -> None:
        try:
            k = bot.sock.recv_into(self.rbuf)
        except BlockingIOError:
            return
        except OSError as e:
            self.lost(bot, f"recv: {e.strerror}")
            return
        if not k:
            self.lost(bot, "closed by the server")
            return
        bot.rx += self.rview[:k]
        self.rx_bytes += k
        self.parse(bot, now, measuring)

    def parse(self, bot: Bot, now: float, measuring: bool) -> None:
        """Count, probe-read and answer the whole messages in ``bot.rx``."""
        buf = bot.rx
        pos = 0
        end = len(buf)
        counts = self.target.counts
        probe = self.target.probe
        st = self.stats
        msgs = 0
        mien = self.cfg["target"] == "mien"
        while end - pos >= 2:
            n = buf[pos + 1] & 0x7F
            head = 2
            if n >= 126:
                head = 4 if n == 126 else 10
                if end - pos < head:
                    break
                n = int.from_bytes(buf[pos + 2 : pos + head], "big")
            stop = pos + head + n
            if stop > end:
                break
            op = buf[pos] & 0x0F
            msgs += 1
            data = op == 0x2 or (op == 0x1 and self.cfg["target"] == "naive")
            if measuring:
                st["ws_bytes"] += head + n
                if data and n:
                    # only the payload's first bytes are looked at
                    k = counts(bytes(buf[pos + head : pos + head + min(n, 64)]), n)
                    st["updates"] += k
                    bot.updates += k
                    if k or (mien and buf[pos + head] == 0x01):  # a frame, or a Snapshot
                        bot.frames += 1
                        gap = now - bot.last_frame
                        if gap > bot.max_gap:
                            bot.max_gap = gap
                        bot.last_frame = now
            if data and bot.record:  # always: a probe's gaze may come as deltas
                arrivals = probe(bytes(buf[pos + head : stop]), self.probes, bot.held, bot.members)
                if measuring:
                    for slot, k in arrivals:
                        self.recv_log.append((bot.room, slot, k, now))
            if op == 0x9 and n < 126:  # a ping: answer it, as RFC 6455 asks
                bot.out += bytes((0x8A, 0x80 | n, 0, 0, 0, 0)) + bytes(buf[pos + head : stop])
            elif op == 0x8:
                code = int.from_bytes(buf[pos + head : pos + head + 2], "big") if n >= 2 else 1005
                self.error(f"close {code}")
            pos = stop
        if pos:
            del buf[:pos]
        if measuring:
            st["messages"] += msgs
        self.total_messages += msgs

    # -- the loop -----------------------------------------------------------------------

    def run(self, go: float) -> None:
        cfg = self.cfg
        m0, m1, stop = go + cfg["measure_from"], go + cfg["measure_to"], go + cfg["stop_after"]
        heap: list[tuple[float, int, int]] = []
        pending: dict[tuple[int, int], Event | Wired] = {}
        for bi, bot in enumerate(self.bots):
            for ai, av in enumerate(bot.avatars):
                ev = next(av.events)
                pending[(bi, ai)] = ev
                heapq.heappush(heap, (go + av.offset + ev.t, bi, ai))
        measuring = False
        measured = False
        next_progress = go + 1.0
        st = self.stats
        while True:
            now = time.time()
            if now >= stop:
                break
            if not measuring and not measured and now >= m0:
                measuring = True
                self.cpu0 = time.process_time()
                for bot in self.bots:
                    bot.tcp0 = tcpinfo.read(bot.sock) if bot.alive else None
                    bot.last_frame = now
            elif measuring and now >= m1:
                measuring = False
                measured = True
                self.cpu_s = time.process_time() - self.cpu0
                for bot in self.bots:
                    bot.tcp1 = tcpinfo.read(bot.sock) if bot.alive else None
                    bot.max_gap = max(bot.max_gap, now - bot.last_frame)
            touched: set[int] = set()
            while heap and heap[0][0] <= now:
                _, bi, ai = heapq.heappop(heap)
                bot = self.bots[bi]
                av = bot.avatars[ai]
                ev = pending[(bi, ai)]
                if bot.alive:
                    if not isinstance(ev, Wired):
                        fields = ev.fields
                        if av.probe >= 0:
                            av.k += 1
                            fields = fields.merge(Fields(gaze=counter_gaze(av.k)))
                    if len(bot.out) > OUT_LIMIT:
                        st["client_skipped"] += 1
                    else:
                        data = ev.data if isinstance(ev, Wired) else self.encode(av, fields)
                        bot.out += data
                        touched.add(bi)
                        if measuring:
                            st["sent_messages"] += 1
                            st["sent_ws_bytes"] += len(data)
                        if av.probe >= 0:
                            self.sent_log.append((bot.room, av.probe, av.k, now))
                nxt = next(av.events)
                pending[(bi, ai)] = nxt
                heapq.heappush(heap, (go + av.offset + nxt.t, bi, ai))
            for bi in touched:
                self.flush_out(self.bots[bi])
            timeout = max(0.0, min(heap[0][0] if heap else stop, stop, next_progress) - time.time())
            for key, _ in self.sel.select(min(timeout, 0.005)):
                bot = key.data
                self.receive(bot, time.time(), measuring)
                if bot.out:
                    self.flush_out(bot)
            if now >= next_progress:
                next_progress += 1.0
                print(f"P {self.total_messages}", flush=True)
        if measuring:  # stopped inside the window (should not happen)
            self.cpu_s = time.process_time() - self.cpu0
            for bot in self.bots:
                bot.tcp1 = tcpinfo.read(bot.sock) if bot.alive else None
                bot.max_gap = max(bot.max_gap, time.time() - bot.last_frame)

    def result(self) -> dict[str, Any]:
        down = up = segs_in = 0
        n_tcp = 0
        per_client_down: list[int] = []
        for bot in self.bots:
            if bot.tcp0 is not None and bot.tcp1 is not None:
                d = bot.tcp1 - bot.tcp0
                down += d.down
                up += d.up
                segs_in += d.segs_in
                n_tcp += 1
                per_client_down.append(d.down)
        return {
            "pid": os.getpid(),
            "bots": len(self.bots),
            "alive": sum(b.alive for b in self.bots),
            "stats": self.stats,
            "tcp": {"clients": n_tcp, "down": down, "up": up, "segs_in": segs_in},
            "errors": self.errors,
            "sent_log": self.sent_log,
            "recv_log": self.recv_log,
            "cpu_s": self.cpu_s,
            "cpus": sorted(os.sched_getaffinity(0)),
            # per receiver alive at the end: node, frames read, largest gap (s), updates
            "receivers": [
                [b.node, b.frames, round(b.max_gap, 6), b.updates] for b in self.bots if b.alive
            ],
        }

    def close(self) -> None:
        for bot in self.bots:
            with contextlib.suppress(OSError):
                bot.sock.close()


def main() -> int:
    cfg = json.loads(sys.stdin.readline())
    worker = Worker(cfg)
    worker.setup()
    print(f"READY {len(worker.bots)}", flush=True)
    worker.run(worker.wait_for_go())
    result = worker.result()
    result["nice"] = os.getpriority(os.PRIO_PROCESS, 0)  # as it ran (--bots-nice)
    worker.close()
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
