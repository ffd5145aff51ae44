"""Real parts for the cluster tests and bench: a redis-server of our own on a free port
(never the shared 127.0.0.1:6379; redis_process.RedisServer), ``mien serve`` nodes
(serve_process.ServeProcess) sharing one SQLite store, the secret and that Redis, and
room members that are real websocket clients: each drives one avatar with a counter in
its gaze (30 Hz) and reads every frame, checking what a client checks (epoch and seq: a
stale or skipped frame is counted, and answered with a SnapshotRequest as a client
does)."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

from mien_loadtest.wire import counter_gaze, gaze_counter
from mien_protocol.codec import decode, decode_control, encode, encode_control
from mien_protocol.errors import CloseCode
from mien_protocol.messages import (
    DEFAULT_FIELDS,
    Delta,
    Fields,
    Hello,
    RoomFrame,
    Roster,
    RosterUpdate,
    Snapshot,
    SnapshotRequest,
    StateUpdate,
)
from mien_protocol.quant import apply_delta

# tests/, for serve_process and redis_process: pytest puts it on sys.path (pythonpath in
# pyproject.toml); bench/cluster_bench.py puts only tests/cluster there
_TESTS = str(Path(__file__).resolve().parents[1])
if _TESTS not in sys.path:
    sys.path.append(_TESTS)

from redis_process import RedisServer  # noqa: E402
from serve_process import ServeProcess, free_port  # noqa: E402

SECRET = "cluster-test-secret-of-forty-bytes-0123"
# what the cluster tests and bench/cluster_bench.py import from here (RedisServer and
# free_port are redis_process's and serve_process's)
__all__ = ["SECRET", "Member", "NodeProcess", "RedisServer", "free_port", "in_sync"]
__all__ += ["cluster_of_three", "report", "spawn_node", "start_nodes", "wait_until"]


class NodeProcess(ServeProcess):
    """One ``mien serve`` of the cluster (serve_process.ServeProcess): ``url`` is its
    websocket base, what Member and bench/cluster_bench.py connect to; ``http`` its HTTP
    base."""

    @property
    def url(self) -> str:
        return self.ws_url


_spawned = itertools.count(1)


def spawn_node(name: str, data_dir: Path, redis_url: str, logdir: Path, **env: str) -> NodeProcess:
    settings = {"secret": SECRET, "redis_url": redis_url, "node_name": name, **env}
    log = logdir / f"node-{name}-{next(_spawned)}.log"
    # the port is spawn's choice, so wait_ready can move it if another server takes it first
    return NodeProcess.spawn(data_dir, log, name=name, settings=settings)


def start_nodes(
    names: list[str], data_dir: Path, redis_url: str, logdir: Path, **env: str
) -> list[NodeProcess]:
    # the first alone: it migrates the store; the others start together once it is up
    nodes = [spawn_node(names[0], data_dir, redis_url, logdir, **env)]
    try:
        nodes[0].wait_ready(120.0)
        nodes += [spawn_node(n, data_dir, redis_url, logdir, **env) for n in names[1:]]
        for n in nodes[1:]:
            n.wait_ready(120.0)
    except BaseException:
        for n in nodes:
            n.stop()
        raise
    return nodes


@contextlib.contextmanager
def cluster_of_three(
    data_dir: Path, workdir: Path, **env: str
) -> Iterator[tuple[RedisServer, list[NodeProcess]]]:
    """A redis-server of its own and three nodes "a", "b", "c" on ``data_dir``'s store
    (a module-scoped fixture's body: test_cluster_traffic, test_cluster_latency)."""
    redis = RedisServer(free_port(), workdir).start()
    try:
        nodes = start_nodes(["a", "b", "c"], data_dir, redis.url, workdir, **env)
        try:
            yield redis, nodes
        finally:
            for n in nodes:
                n.stop()
    finally:
        redis.stop()


@dataclass
class Member:
    """A real websocket client that drives one avatar and reads every frame."""

    name: str
    url: str
    token: str
    avatar: str
    version: int = 4
    heavy: bool = False  # also 40 expression weights a message (big frames)
    ws: ClientConnection | None = None
    slot: int = -1
    roster: dict[int, str] = field(default_factory=dict)  # slot -> avatar id
    state: dict[int, Fields] = field(default_factory=dict)  # slot -> state held
    epoch: int = -1
    seq: int = 0
    synced: bool = False  # holds a Snapshot and every frame since
    k: int = 0
    sent: dict[int, float] = field(default_factory=dict)  # counter -> when sent
    frames: list[float] = field(default_factory=list)  # when each frame came
    snapshots: list[tuple[float, int]] = field(default_factory=list)  # (when, epoch)
    stale: int = 0  # frames of an epoch other than the Snapshot's
    gaps: int = 0  # frames that skipped a seq
    closed: int | None = None  # close code, once closed
    tasks: list[asyncio.Task[None]] = field(default_factory=list)

    async def start(self, timeout: float = 15.0) -> Member:
        """Join and wait for the first Snapshot. A 1013 (try again later: the node does
        not know the room's owner yet, or the owner did not answer) is tried again, as
        the clients do, until ``timeout``."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return await self._start(max(1.0, deadline - time.monotonic()))
            except RuntimeError:
                if self.closed != CloseCode.TRY_AGAIN_LATER or time.monotonic() > deadline:
                    raise
            await self.stop()
            self.closed, self.synced, self.tasks = None, False, []
            await asyncio.sleep(0.25)

    async def _start(self, timeout: float) -> Member:
        self.ws = await connect(
            f"{self.url}/ws?token={self.token}", open_timeout=timeout, max_queue=None
        )
        try:
            await self.ws.send(encode_control(Hello(self.version, self.token)))
        except ConnectionClosed as exc:  # refused at once (room full, ...)
            self.closed = exc.rcvd.code if exc.rcvd is not None else -1
            raise RuntimeError(f"{self.name}: closed {self.closed} while joining") from exc
        self.tasks = [asyncio.create_task(self._read()), asyncio.create_task(self._drive())]
        deadline = time.monotonic() + timeout
        while not self.synced:
            if self.closed is not None:
                raise RuntimeError(f"{self.name}: closed {self.closed} while joining")
            if time.monotonic() > deadline:
                raise RuntimeError(f"{self.name}: no Snapshot in {timeout} s")
            await asyncio.sleep(0.01)
        return self

    async def stop(self) -> None:
        for t in self.tasks:
            t.cancel()
        for t in self.tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        if self.ws is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.ws.close(), 2)

    async def _drive(self) -> None:
        while True:
            await asyncio.sleep(1 / 30)
            if self.slot < 0 or self.ws is None:
                continue
            self.k += 1
            self.sent[self.k] = time.monotonic()
            if len(self.sent) > 4000:
                for old in list(self.sent)[:1000]:
                    del self.sent[old]
            weights = None
            if self.heavy:
                weights = tuple((i, ((self.k * 7 + i * 13) % 250 + 5) / 255) for i in range(40))
            msg = StateUpdate(self.slot, Fields(gaze=counter_gaze(self.k), expressions=weights))
            with contextlib.suppress(Exception):
                await self.ws.send(encode(msg, self.version))

    async def _read(self) -> None:
        assert self.ws is not None
        try:
            async for raw in self.ws:
                now = time.monotonic()
                if isinstance(raw, str):
                    self._control(raw)
                    continue
                msg = decode(raw, self.version)
                if isinstance(msg, Snapshot):
                    got = {e.slot: e.fields for e in msg.entries}
                    self.state = {
                        j.slot: DEFAULT_FIELDS.merge(got.get(j.slot, Fields()))  # type: ignore[arg-type]
                        for j in msg.members
                    }
                    self.epoch, self.seq, self.synced = msg.epoch, msg.seq, True
                    self.snapshots.append((now, msg.epoch))
                elif isinstance(msg, RoomFrame):
                    self._frame(msg, now)
        except Exception:
            pass
        finally:
            if self.ws is not None and self.ws.close_code is not None:
                self.closed = self.ws.close_code
            elif self.closed is None:
                self.closed = -1

    def _control(self, raw: str) -> None:
        msg = decode_control(raw)
        if isinstance(msg, Roster):
            self.roster = {m.slot: m.avatar_id for m in msg.members}
            if msg.driven:
                self.slot = msg.driven[0]
        elif isinstance(msg, RosterUpdate):
            for s in msg.left:
                self.roster.pop(s, None)
            for m in msg.members:
                self.roster[m.slot] = m.avatar_id

    def _frame(self, msg: RoomFrame, now: float) -> None:
        if not self.synced:
            return  # waiting for the Snapshot it asked for
        if msg.epoch != self.epoch:
            self.stale += 1
        elif msg.seq != (self.seq + 1) & 0xFFFF:
            self.gaps += 1
        else:
            self.seq = msg.seq
            self.frames.append(now)
            for s in msg.leaves:
                self.state.pop(s, None)
            for j in msg.joins:
                self.state[j.slot] = DEFAULT_FIELDS
            for e in msg.updates:
                f = e.fields
                base = self.state.get(e.slot, DEFAULT_FIELDS)
                if isinstance(f, Delta):
                    f = apply_delta(base, f)
                self.state[e.slot] = base.merge(f)
            return
        self.synced = False  # as a client does: ask for a Snapshot
        assert self.ws is not None
        ask = encode(SnapshotRequest(), self.version)
        asyncio.get_running_loop().create_task(self.ws.send(ask))

    def counter_of(self, avatar: str) -> int | None:
        """The counter this member holds for ``avatar`` (None: not in its room view)."""
        for slot, a in self.roster.items():
            if a == avatar:
                f = self.state.get(slot)
                if f is None or f.gaze is None:
                    return None
                return gaze_counter(round(f.gaze[0] * 127), round(f.gaze[1] * 127))
        return None

    def holds(self, avatar: str) -> bool:
        return avatar in self.roster.values() and any(
            a == avatar and s in self.state for s, a in self.roster.items()
        )

    def fresh(self, other: Member, since: float) -> bool:
        """This member holds a value ``other`` sent after ``since``."""
        k = self.counter_of(other.avatar)
        if k is None:
            return False
        sent = other.sent.get(k)
        return sent is not None and sent >= since

    def rate(self, t0: float, t1: float) -> float:
        return sum(1 for t in self.frames if t0 <= t < t1) / max(1e-9, t1 - t0)


def report(members: list[Member], since: float) -> str:
    """What each member holds (for a failed wait)."""
    lines = []
    for m in members:
        seen = {o.name: (m.counter_of(o.avatar), o.k) for o in members if o is not m}
        lines.append(
            f"{m.name}: synced={m.synced} epoch={m.epoch} seq={m.seq} closed={m.closed} "
            f"stale={m.stale} gaps={m.gaps} frames={len(m.frames)} roster={sorted(m.roster)} "
            f"fresh={[o.name for o in members if o is not m and m.fresh(o, since)]} seen={seen}"
        )
    return "\n".join(lines)


def in_sync(members: list[Member], since: float) -> bool:
    """Every member holds, of every other member, a value sent after ``since``."""
    return all(m.synced and m.fresh(o, since) for m in members for o in members if o is not m)


async def wait_until(check: Any, timeout: float, step: float = 0.02, why: Any = None) -> float:
    """Seconds until ``check()`` holds (raises TimeoutError, with ``why()``, after
    ``timeout``)."""
    t0 = time.monotonic()
    while not check():
        if time.monotonic() - t0 > timeout:
            raise TimeoutError(why() if why is not None else "")
        await asyncio.sleep(step)
    return time.monotonic() - t0
