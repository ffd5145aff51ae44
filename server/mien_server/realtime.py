"""The realtime side's facade: ``Realtime(settings, directory, secret=...)`` owns the
rooms of this node, their frame loops, the connection limits and the metrics, and gives
``create_app`` a router (``/ws``), ``start``/``stop`` and ``metrics_text``. Room logic is
in ``room`` (no I/O), byte moving in ``ws``; this module joins them to time and sockets.

When a room's frame goes out: updates are merged into the room as they arrive (on the
bytes, synchronously, straight from the protocol's ``data_received``); the first change
wakes the room's task, which flushes ``frame_delay_s`` later (so the changes of that window
share one frame) but never sooner than ``1 / max_frame_hz`` after the previous frame. A
lone update waits at most the delay, not a whole tick; a busy room sends at most
``max_frame_hz`` frames a second, each holding the latest state of every avatar that
changed. When the node is overloaded the loop runs late, frames come less often and hold
more avatars each: delivered updates per second hold up, and no avatar falls further
behind than one frame. One flush = one encoding whose bytes, framed once, are written to
every member whose socket can take it now; a member that cannot is skipped and later gets
a Snapshot (latest state wins). When the loop runs late (the node is overloaded), the room
stretches its frame gap (up to one tick): fewer, fuller frames carry the same state with
fewer writes. Frames keep to a grid (each due a gap after the previous one was due), so one
late frame does not push back the ones after it. Slow receivers do not stretch the gap:
they are skipped, never waited for. Big rooms send fewer frames by design: members x frames
a second stays within ``max_room_writes_per_s`` (but at least ``tick_hz`` frames a
second), since a write per member per frame, on both ends, is what a big room's cost is
made of."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Coroutine, Hashable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any
from urllib.parse import parse_qs, urlsplit

from fastapi import APIRouter
from starlette.routing import WebSocketRoute
from starlette.types import Receive, Scope, Send

from mien_protocol.blocks import parse_state_update
from mien_protocol.codec import SUPPORTED_VERSIONS, decode, decode_control, encode, encode_control
from mien_protocol.control import MAX_CONTROL_SIZE, MAX_LATENCY_MS
from mien_protocol.errors import CloseCode, ProtocolError
from mien_protocol.manifest import manifest_url
from mien_protocol.messages import (
    DELTA_VERSION,
    MOUTH_VERSION,
    ErrorMessage,
    Hello,
    Latency,
    Ping,
    Pong,
    SnapshotRequest,
    StateUpdate,
)

from . import framing
from .auth import Claims, Tokens
from .backplane import (
    AvatarJoined,
    AvatarLeft,
    AvatarState,
    Backplane,
    Event,
    InProcessBackplane,
)
from .directory import AvatarInfo, Directory, Revocation, RoomInfo
from .errors import MienError, Refusal, RoomError, refusal
from .framing import Payload
from .limits import ConnectionCounter, Penalties, TokenBucket, Verdict
from .metrics import Metrics
from .room import Flush, MemberState, Room
from .settings import Settings
from .ws import PROTOCOL_KEY, REFUSAL, Connection

if TYPE_CHECKING:
    from .cluster import ClusterRoom, NaiveBackplane, Node

__all__ = ["Realtime", "Refusal", "WsEndpoint"]

log = logging.getLogger("mien.realtime")


@dataclass(frozen=True, slots=True)
class Ticket:
    """An admitted handshake: checked token, room and avatars (before accept)."""

    token: str
    claims: Claims
    room: RoomInfo
    avatars: tuple[AvatarInfo, ...]
    address: str


#: The most often a room tells its v4 members their latencies (SPEC.md "Latency").
LATENCY_EVERY_S = 2.0


def round_trips(members: dict[Hashable, MemberState]) -> dict[int, int]:
    """Slot -> ms: the round trip of the connection of this node driving each slot (none
    for a connection with no answered probe yet, or a member on another node)."""
    ms: dict[int, int] = {}
    for conn, member in members.items():
        if isinstance(conn, Connection) and conn.rtt >= 0 and member.driven:
            v = min(MAX_LATENCY_MS, round(conn.rtt * 1000))
            for slot in member.driven:
                ms[slot] = v
    return ms


class LatencyBook:
    """What one room's members on this node were told of the drivers' round trips (v4
    Latency, SPEC.md): ``held``, the figures they hold (slot -> ms), and ``told``, the
    members that hold them. The same book serves one node, a cluster's owner and its
    followers (each with the figures it has), and (``changes`` alone) what a follower
    last sent its owner."""

    __slots__ = ("held", "moved", "told")

    def __init__(self) -> None:
        self.held: dict[int, int] = {}
        self.told: set[Connection] = set()
        self.moved = False  # the last pass changed ``held``

    def changes(self, ms: dict[int, int]) -> tuple[dict[int, int], bool]:
        """Bring ``held`` to ``ms``: the slots that are new or moved by more than 1 ms
        (taken in), and whether any slot was dropped (no longer in ``ms``: a receiver
        drops a slot that leaves with the roster)."""
        held = self.held
        gone = [s for s in held if s not in ms]
        for slot in gone:
            del held[slot]
        changed = {s: v for s, v in ms.items() if s not in held or abs(v - held[s]) > 1}
        held.update(changed)
        self.moved = bool(changed or gone)
        return changed, bool(gone)

    def tell(self, ms: dict[int, int], members: list[Connection]) -> int:
        """One report pass: ``members`` (this node's v4 members that hold the Roster) are
        told ``ms`` -- one that holds the previous reports gets only the slots that moved
        (none: nothing is written), one that does not (new, or it was reading too slowly
        at a pass) gets them all; each of the two is encoded and framed once, so a big
        room's report costs a few bytes per change, not per driver. Returns the bytes
        written."""
        changed, _ = self.changes(ms)
        held, told = self.held, self.told
        now_told: set[Connection] = set()
        texts: dict[bool, tuple[str, bytes]] = {}  # whole report?, (text, framed)
        sent = 0
        for conn in members:
            whole = conn not in told
            if not (held if whole else changed):
                now_told.add(conn)  # nothing new to tell it: it holds what there is
                continue
            if not conn.writable():
                continue  # reading slowly: it gets the whole report at a later pass
            if whole not in texts:
                body = held if whole else changed
                text = encode_control(Latency(tuple(sorted(body.items()))))
                texts[whole] = (text, framing.message(text))
            text, framed = texts[whole]
            sent += conn.send([text], _framed_as(framed))
            now_told.add(conn)
        self.told = now_told
        return sent


def _framed_as(framed: bytes) -> Callable[[Payload], bytes]:
    """A ``frame`` function for ``Connection.send`` that gives the one framing made."""
    return lambda _payload: framed


class FrameCache:
    """The framing of what one flush writes to many members, owned by the room's runtime:
    the frame of each protocol generation (``Flush.frame_for`` of every spoken version;
    generations with the same bytes share one) is framed once per flush, and the last two
    other payloads are kept too (the Roster and the Snapshot that every member catching
    up gets, in turn), so a payload written to many members costs one framing, not one
    each."""

    __slots__ = ("_flush", "_others")

    def __init__(self) -> None:
        self._flush: list[tuple[Payload, bytes]] = []  # this flush's frames, framed
        self._others: list[tuple[Payload, bytes]] = []  # newest last, at most two

    def set(self, flush: Flush) -> dict[int, tuple[bytes, int]]:
        """Frame this flush's frames; returns, per protocol version, the framed frame
        and its payload size."""
        self._flush = []
        out: dict[int, tuple[bytes, int]] = {}
        for version in SUPPORTED_VERSIONS:
            payload = flush.frame_for(version)
            out[version] = (self._framed(payload), len(payload))
        return out

    def _framed(self, payload: Payload) -> bytes:
        for p, framed in self._flush:
            if p is payload:
                return framed
        framed = framing.message(payload)
        self._flush.append((payload, framed))
        return framed

    def frame(self, payload: Payload) -> bytes:
        """``payload`` framed (``framing.message``), from the cache when it is one of its."""
        for p, framed in self._flush:
            if p is payload:
                return framed
        others = self._others
        for p, framed in others:
            if p is payload:
                return framed
        framed = framing.message(payload)
        if len(others) == 2:
            del others[0]
        others.append((payload, framed))
        return framed


class Manifests:
    """The v5 asset manifests this node made sure are stored (``Directory.put_manifest``):
    a Roster names an avatar's manifest URL, which must serve from whichever node a member
    asks. The store writes one whenever an avatar's files are set; this covers avatars
    stored before v5 and assets that reach this node from another (cluster), once per
    (avatar, manifest) per node, then from memory."""

    #: Forget what was seen past this many (a re-check is one read).
    LIMIT = 1 << 16

    def __init__(self, directory: Directory) -> None:
        self.directory = directory
        self.known: set[tuple[str, str]] = set()  # (avatar id, manifest URL)
        self._pending: dict[tuple[str, str], asyncio.Task[None]] = {}

    async def ensure(self, avatar_id: str, assets: dict[str, str]) -> None:
        task = self._task(avatar_id, assets)
        if task is not None:
            await asyncio.shield(task)  # a handshake given up on leaves the write going

    def ensure_soon(self, avatar_id: str, assets: dict[str, str]) -> None:
        """``ensure`` in the background (where a node learns of assets it did not store)."""
        self._task(avatar_id, assets)

    def _task(self, avatar_id: str, assets: dict[str, str]) -> asyncio.Task[None] | None:
        key = (avatar_id, manifest_url(assets))
        if key in self.known:
            return None
        task = self._pending.get(key)
        if task is None:
            task = asyncio.get_running_loop().create_task(self._put(key, assets))
            self._pending[key] = task
            task.add_done_callback(lambda _t: self._pending.pop(key, None))
        return task

    def close(self) -> None:
        for task in list(self._pending.values()):
            task.cancel()

    async def _put(self, key: tuple[str, str], assets: dict[str, str]) -> None:
        try:
            await self.directory.put_manifest(key[0], assets)
        except Exception as e:  # the store may be briefly unreachable: asked again later
            log.warning("manifest of avatar %s not stored: %s", key[0][:64], e)
            return
        if len(self.known) >= self.LIMIT:
            self.known.clear()
        self.known.add(key)


class RoomRuntime:
    """A Room with its frame task and its connections."""

    def __init__(self, rt: Realtime, info: RoomInfo, epoch: int) -> None:
        self.rt = rt
        s = rt.settings
        limit = min(s.max_members_per_room, info.max_members or 1 << 30)
        self.room = Room(
            info.id,
            epoch,
            library_version=info.library_version,
            max_members=limit,
            presence_interval=s.presence_interval_s,
        )
        self.delay = max(0.0, s.frame_delay_s)
        # in a cluster each frame is a Redis publish: one a tick unless set
        hz = (
            s.max_frame_hz
            if rt.cluster is None
            else min(s.max_frame_hz, s.cluster_frame_hz or s.tick_hz)
        )
        self.fastest = self.min_gap = self.gap = 1.0 / hz
        self.tick = 1.0 / s.tick_hz
        self.max_writes = max(1.0, s.max_room_writes_per_s)
        # an overloaded loop stretches the gap between frames, to one tick at most: members
        # sample at tick_hz, so a room sending fewer frames than that is frames missing
        # (two ticks gave 20 frames a second at N = 1000, docs/PERFORMANCE.md)
        self.max_gap = max(self.min_gap, self.tick)
        self.loop = asyncio.get_running_loop()
        self.dirty = asyncio.Event()
        self.first_change: float | None = None
        self.last_flush = self.last_due = -1e9
        # hot counters as plain ints, added to the Prometheus series at scrape time
        self.n_in = self.n_out = self.n_coalesced = self.n_dropped = self.n_skipped = 0
        self.n_frames = 0
        m = rt.metrics
        self.m_in = m.bytes_in.labels(info.id)
        self.m_out = m.bytes_out.labels(info.id)
        self.m_members = m.members.labels(info.id)
        self.m_frames = m.frames.labels(info.id)
        self.m_coalesced = m.coalesced.labels(info.id)
        self.m_dropped = m.dropped.labels(info.id, "rate")
        self.m_skipped = m.skipped.labels(info.id)
        self.frames = FrameCache()
        # v4 Latency reports: when the last pass ran; what this node's members were told
        # and who holds it; (cluster follower) what went to the owner of our drivers'
        # figures (its ``changes`` alone)
        self.latency_at = -1e9
        self.latency = LatencyBook()
        self.latency_up = LatencyBook()
        self.unsubscribe = rt.backplane.subscribe(rt.node, info.id, self.on_remote)
        # the room's share of the cluster (MIEN_REDIS_URL; cluster.py), None on one node
        self.link: ClusterRoom | None = None if rt.cluster is None else rt.cluster.attach(self)
        self.task = asyncio.create_task(self.run(), name=f"mien-room-{info.id}")

    def sync_metrics(self) -> None:
        for metric, attr in (
            (self.m_in, "n_in"),
            (self.m_out, "n_out"),
            (self.m_coalesced, "n_coalesced"),
            (self.m_dropped, "n_dropped"),
            (self.m_skipped, "n_skipped"),
            (self.m_frames, "n_frames"),
        ):
            n = getattr(self, attr)
            if n:
                metric.inc(n)
                setattr(self, attr, 0)

    def changed(self) -> None:
        if self.first_change is None:
            self.first_change = self.loop.time()
            self.dirty.set()

    def changed_at(self, t: float) -> None:
        """A change made at ``t`` (on another node: it waited there already)."""
        if self.first_change is None or t < self.first_change:
            self.first_change = t
            self.dirty.set()

    async def run(self) -> None:
        loop = self.loop
        while True:
            await self.dirty.wait()
            link = self.link
            if link is not None:
                if not link.owner:  # a follower: its changes go to the owner
                    await link.follower_step()
                    continue
                if link.busy():  # the last publish is not out: no backlog behind it
                    await link.wait_sent()
            first = self.first_change
            if first is None:
                first = self.first_change = loop.time()
            # Frames keep to a grid: the next is due a gap after the previous one was due,
            # not after it ran, so a frame the loop ran late does not push back every later
            # one (a few ms late on each made a 30 Hz room send ~23 frames a second); never
            # closer than 1 / max_frame_hz to the previous frame.
            due = max(first + self.delay, self.last_due + self.gap, self.last_flush + self.fastest)
            wait = due - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            late = loop.time() - due
            # a frame more than a gap late starts the grid afresh (no burst to catch up)
            self.last_due = due if late < self.gap else due + late
            # the loop ran late (the node is overloaded): stretch the gap, so frames get
            # fewer and fuller (the same state in fewer writes); shrink it back when not
            if late > self.gap / 2:
                self.gap = min(self.max_gap, self.gap * 1.25)
            elif self.gap > self.min_gap:
                self.gap = max(self.min_gap, self.gap / 1.05)
            if link is not None and link.owner:  # changes on their way from other nodes
                await link.wait_uplinks()
            self.dirty.clear()
            # a big room: members x frames/s within max_writes, at least one frame a tick
            members = len(self.room.members)
            self.min_gap = max(self.fastest, min(self.tick, members / self.max_writes))
            self.gap = max(self.gap, self.min_gap)
            try:
                self.flush_now()
            except Exception:  # a bug: log it, keep the room alive
                log.exception("room %s: flush failed", self.room.id)
            if self.room.has_work():  # catch-ups, announcements not yet due
                self.changed()

    def flush_now(self) -> None:
        t0 = time.perf_counter()
        first, self.first_change = self.first_change, None
        now = self.last_flush = self.loop.time()
        flush = self.room.flush(now)
        self.deliver(flush)
        if now - self.latency_at >= LATENCY_EVERY_S:
            self.report_latency(now)
        if flush is not None:
            t1 = time.perf_counter()
            m = self.rt.metrics
            m.tick.observe(t1 - t0)
            self.n_frames += 1
            if first is not None:
                m.flush_delay.observe(self.loop.time() - first)
            if flush.updates:
                m.avatar_bytes.observe(len(flush.frame_for(DELTA_VERSION)) / flush.updates)

    def deliver(self, flush: Flush | None) -> None:
        """One pass over the members: the framed frame to every up-to-date member that
        can take it now, the Roster/Snapshot path to the others."""
        room = self.room
        cache = self.frames
        framed_by = {} if flush is None else cache.set(flush)  # version -> (framed, size)
        sent = skipped = 0
        route = room.route  # the room decides, for this pass and for catch_up alike
        for conn, member in list(room.members.items()):
            if not isinstance(conn, Connection):  # on another node: deliver_remote
                continue
            payloads = route(member, flush, conn.writable())
            if payloads is None:  # LIVE: the shared frame, framed once for all
                assert flush is not None
                if conn.transport is None:  # uvicorn's stock protocol: an ASGI send
                    sent += conn.send([flush.frame_for(member.version)], cache.frame)
                else:
                    framed, size = framed_by[member.version]
                    conn.send_framed(framed)
                    sent += size
            elif payloads:
                sent += conn.send(payloads, cache.frame)
            elif flush is not None:
                skipped += 1
        self.n_out += sent
        self.n_skipped += skipped
        if self.link is not None and self.link.owner:
            self.link.deliver_remote(flush)

    def report_latency(self, now: float) -> None:
        """Tell v4 members each driving connection's round trip (``Connection.rtt``), at
        most every LATENCY_EVERY_S (``LatencyBook.tell``: the whole report to a member not
        yet told, then the slots that moved). In a cluster (cluster.py) the report covers
        every node's drivers: the owner adds the figures the followers sent it and puts
        the room-wide map in its next down message; a follower (called when that message
        comes) sends the owner its own drivers' figures when they moved and tells its
        members the owner's map (with its own drivers' latest figures)."""
        self.latency_at = now
        members = self.room.members
        own = round_trips(members)
        link = self.link
        if link is not None and not link.owner:
            changed, dropped = self.latency_up.changes(own)
            if changed or dropped or link.latency_resend:
                link.send_latency(self.latency_up.held)
            self.n_out += self.latency.tell({**link.room_latency, **own}, link.live_v4())
            return
        figures = own if link is None else {**link.remote_latency(), **own}
        v4 = [
            conn
            for conn, member in members.items()
            # never to v1-v3 (their wire has no such message), and only after the Roster
            if isinstance(conn, Connection)
            and member.version >= MOUTH_VERSION
            and member.roster_seen >= 0
        ]
        self.n_out += self.latency.tell(figures, v4)
        if link is not None:
            link.publish_latency(self.latency.held, self.latency.moved)

    def catch_up(self, conn: Connection) -> None:
        """Write what a member that needs a Snapshot (or is new) needs now, if its socket
        can take it."""
        member = self.room.members.get(conn)
        if self.link is not None and not self.link.owner:
            return  # a follower's members get theirs from the owner
        if member is not None:
            payloads = self.room.route(member, None, conn.writable())
            if payloads:
                self.n_out += conn.send(payloads, self.frames.frame)
            if self.room.behind:
                self.changed()

    def on_remote(self, event: Event) -> None:
        room = self.room
        if isinstance(event, AvatarState):
            if room.update_remote(event.avatar_id, event.fields):
                self.n_coalesced += 1
        elif isinstance(event, AvatarJoined):
            room.seat_remote(event.avatar_id, event.assets)
            self.rt.manifests.ensure_soon(event.avatar_id, dict(event.assets))
        elif isinstance(event, AvatarLeft):
            room.unseat_remote(event.avatar_id)
        self.changed()

    def resync(self, conn: Connection) -> None:
        """The member asked for a Snapshot (it saw a gap)."""
        if self.link is not None and not self.link.owner:
            self.link.resync(conn)
            return
        self.room.resync(conn)
        self.catch_up(conn)

    def close(self) -> None:
        self.unsubscribe()
        if self.link is not None:
            self.link.close()
        self.task.cancel()
        self.rt.metrics.forget_room(self.room.id)


class Session:
    """One joined connection: turns its messages into room operations, synchronously
    (``feed`` runs inside the protocol's ``data_received``); raises Refusal to close."""

    __slots__ = (
        "avatars",
        "bucket",
        "conn",
        "loop",
        "max_bytes",
        "room",
        "rt",
        "runtime",
        "update_sizes",
        "version",
    )

    def __init__(
        self,
        rt: Realtime,
        runtime: RoomRuntime,
        conn: Connection,
        slots: tuple[int, ...],
        version: int,
    ) -> None:
        self.rt = rt
        self.runtime = runtime
        self.room = runtime.room
        self.conn = conn
        self.version = version
        self.loop = asyncio.get_running_loop()
        s = rt.settings
        self.max_bytes = s.max_frame_bytes
        self.bucket = TokenBucket(s.rate_per_s, s.rate_burst, self.loop.time())
        self.avatars = {slot: self.room.seats[slot].avatar_id for slot in slots}
        self.update_sizes = rt.metrics.update_bytes

    def feed(self, data: bytes) -> None:
        """Handle one binary message."""
        rr = self.runtime
        n = len(data)
        rr.n_in += n
        if n > self.max_bytes:
            raise Refusal(CloseCode.MESSAGE_TOO_BIG, f"message of {n} bytes is over the limit")
        verdict = self.bucket.take(self.loop.time())
        if verdict is not Verdict.ACCEPT:
            if verdict is Verdict.CLOSE:
                raise Refusal(CloseCode.RATE_LIMITED, "rate limited: too many messages")
            rr.n_dropped += 1
            return
        if n and data[0] == 0x02:  # StateUpdate: the hot path, on the bytes
            slot, block = parse_state_update(data, self.version)
            if self.room.update_block(self.conn, slot, block):
                rr.n_coalesced += 1
            self.update_sizes.add(n)
            rr.changed()
            bp = self.rt.backplane
            if bp.has_peers(self.rt.node, self.room.id):
                msg = decode(data, self.version)
                assert isinstance(msg, StateUpdate)
                bp.publish(self.rt.node, self.room.id, AvatarState(self.avatars[slot], msg.fields))
            return
        msg = decode(data, self.version)
        if isinstance(msg, SnapshotRequest):
            rr.resync(self.conn)
        elif isinstance(msg, Ping):
            self.conn.send([encode(Pong(msg.nonce), self.version)])
        elif not isinstance(msg, Pong):
            raise Refusal(CloseCode.PROTOCOL_ERROR, f"{type(msg).__name__} is server-to-client")

    def on_text(self, text: str) -> None:
        self.runtime.n_in += len(text)
        msg = decode_control(text, MAX_CONTROL_SIZE)
        if isinstance(msg, ErrorMessage):
            return
        raise Refusal(CloseCode.PROTOCOL_ERROR, f"unexpected {type(msg).__name__} message")


class Realtime:
    """Rooms, websockets, limits and metrics of one server node."""

    def __init__(
        self,
        settings: Settings,
        directory: Directory,
        *,
        secret: str | None = None,
        backplane: Backplane | None = None,
        node: str = "local",
    ) -> None:
        key = secret if secret is not None else settings.secret
        if not key:
            raise ValueError("Realtime needs the token secret (secret=... or settings.secret)")
        self.settings = settings
        self.directory = directory
        self.manifests = Manifests(directory)
        self.secret = key
        self.tokens = Tokens(
            secret=key,
            public_key=settings.jwt_public_key or None,
            issuer=settings.jwt_issuer,
            audience=settings.jwt_audience,
            max_lifetime_s=settings.jwt_max_lifetime_s,
        )
        self.tokens.algorithms()  # a bad MIEN_JWT_PUBLIC_KEY fails here, at start-up
        # each joined connection's room and token claims (revocations end sessions by them)
        self.claims_of: dict[Connection, tuple[str, Claims]] = {}
        self._revocation_poll: asyncio.Task[None] | None = None
        self._ending: set[asyncio.Task[None]] = set()
        self.node = node
        self.backplane: Backplane = backplane if backplane is not None else InProcessBackplane()
        self.cluster: Node | None = None  # rooms across nodes (MIEN_REDIS_URL), from start
        self._naive: NaiveBackplane | None = None  # MIEN_CLUSTER_DESIGN=naive (bench only)
        self.metrics = Metrics()
        self.counter = ConnectionCounter(
            settings.max_connections_per_client, settings.max_connections
        )
        self.penalties = Penalties(max(1.0, settings.rate_burst / settings.rate_per_s))
        self.rooms: dict[str, RoomRuntime] = {}
        self.connections: set[Connection] = set()
        # Epochs fit one varint byte (1..127, SPEC 5.4) and differ from the last run's:
        # they start from the clock (tenths of a second) and advance per room created.
        self._epoch = int(time.time() * 10)
        self._watchdog: asyncio.Task[None] | None = None
        self._closing = False
        # set by drain.drain (SIGTERM): why new joins are refused; None while serving
        self.draining: str | None = None
        self.router = APIRouter()
        self.router.routes.append(WebSocketRoute("/ws", WsEndpoint(self)))

    # -- lifecycle -----------------------------------------------------------------------

    async def start(self) -> None:
        self._closing = False
        if self.settings.redis_url and self.settings.cluster_design == "naive":
            from .cluster import NaiveBackplane  # bench/cluster_bench.py's comparison

            naive = NaiveBackplane(self.settings.redis_url, self.settings.node_name)
            await naive.start()
            self.backplane = naive
            self._naive = naive
        elif self.settings.redis_url and self.cluster is None:
            from .cluster import Node  # redis is imported only by a clustered node

            self.cluster = Node(self.settings, self.settings.redis_url, self.settings.node_name)
            self.cluster.on_event = self.on_cluster_event
            self.cluster.on_reconnect = self.recheck_avatars
            await self.cluster.start()
        self._watchdog = asyncio.create_task(self._watch(), name="mien-send-watchdog")
        self._revocation_poll = asyncio.create_task(
            self._watch_revocations(), name="mien-revocations"
        )

    async def stop(self) -> None:
        self._closing = True
        for task in (self._watchdog, self._revocation_poll):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        for conn in list(self.connections):
            await conn.close(CloseCode.SERVICE_RESTART, CloseCode.SERVICE_RESTART.reason)
        if self.cluster is not None:
            await self.cluster.stop()
            self.cluster = None
        if self._naive is not None:
            await self._naive.stop()
            self._naive = None
        for rr in list(self.rooms.values()):
            rr.close()
        self.rooms.clear()
        self.manifests.close()

    def metrics_text(self) -> bytes:
        self.metrics.connections.set(len(self.connections))
        for rr in self.rooms.values():
            rr.sync_metrics()
        return self.metrics.text()

    def count_close(self, code: int) -> None:
        self.metrics.closed.labels(str(int(code))).inc()

    async def _watch(self) -> None:
        """Close members whose send buffer stays full past send_timeout_s (SLOW_CONSUMER):
        abort, since a stalled peer would never read a close frame."""
        timeout = self.settings.send_timeout_s
        interval = min(1.0, timeout / 4)
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(interval)
            now = loop.time()
            for conn in list(self.connections):
                # blocked: bytes it has not taken, or frames it has not read (read probes)
                if conn.buffered() == 0 and not conn.lagging():
                    conn.blocked_since = None
                elif conn.blocked_since is None:
                    conn.blocked_since = now
                elif now - conn.blocked_since > timeout:
                    self.count_close(CloseCode.SLOW_CONSUMER)
                    conn.abort()

    # -- revocations ---------------------------------------------------------------------

    def revoked(self, rev: Revocation) -> int:
        """End this node's sessions whose token ``rev`` refuses (close 4001 with the
        reason, after an error message). -> sessions ended."""
        reason = "token revoked" if rev.jti is not None else "token revoked (room-wide)"
        return self.end_sessions(
            lambda room, claims: rev.refuses(room, claims.jti, claims.issued_at),
            CloseCode.BAD_TOKEN,
            reason,
        )

    def end_sessions(
        self, match: Callable[[str, Claims], bool], code: CloseCode, reason: str
    ) -> int:
        """Close every joined connection whose (room id, token claims) ``match``es with
        ``code`` and ``reason``; its session leaves the room as on any close."""
        ended = 0
        for conn, (room_id, claims) in list(self.claims_of.items()):
            if conn.closed or not match(room_id, claims):
                continue
            ended += 1
            self.count_close(code)
            self._background(self.refuse(conn, Refusal(code, reason)))
        return ended

    async def _watch_revocations(self) -> None:
        """Revocations made on other nodes (the store is shared): end their sessions here
        too, within ``revocation_poll_s``. A failed look is logged and retried."""
        cursor: int | None = None
        while True:
            try:
                cursor, revs = await self.directory.revocations_since(cursor)
                for rev in revs:
                    self.revoked(rev)
            except Exception as e:  # the store may be briefly unreachable
                log.warning("revocation poll failed: %s", e)
            await asyncio.sleep(self.settings.revocation_poll_s)

    # -- handshake -------------------------------------------------------------------------

    def origin_allowed(self, headers: dict[str, str]) -> bool:
        origin = headers.get("origin")
        if origin is None:
            return True  # not a browser: the token decides
        origin = origin.rstrip("/").lower()
        allowed = {o.rstrip("/").lower() for o in self.settings.allowed_origins}
        if self.settings.public_url:
            u = urlsplit(self.settings.public_url)
            allowed.add(f"{u.scheme}://{u.netloc}".lower())
        if origin in allowed:
            return True
        host = headers.get("host", "").lower()
        u = urlsplit(origin)
        return bool(host) and u.scheme in ("http", "https") and u.netloc == host

    async def admit(self, headers: dict[str, str], address: str, token: str) -> Ticket:
        """Every check that can be made before accept. On success the connection is
        counted (``release`` undoes it); raises Refusal otherwise."""
        if self._closing:
            raise Refusal(CloseCode.SERVICE_RESTART)
        if self.draining is not None:  # a load balancer may retry a 503 on another node
            raise Refusal(CloseCode.SERVICE_RESTART, self.draining, deny_status=503)
        if not self.origin_allowed(headers):
            raise Refusal(CloseCode.POLICY_VIOLATION, "origin not allowed", deny_status=403)
        if self.penalties.active(token, time.monotonic()):
            raise Refusal(CloseCode.RATE_LIMITED, "rate limited: retry later", deny_status=429)
        claims = self.tokens.verify(token, kind="join")  # TokenError: 4001/4002
        self.counter.acquire(address)  # LimitExceeded: 1013
        try:
            info = await self.directory.room(claims.room)
            if info is None:
                raise Refusal(CloseCode.UNKNOWN_ROOM, f"unknown room {claims.room[:64]}")
            avatars = []
            for avatar_id in claims.avatars:
                a = await self.directory.avatar(avatar_id)
                if a is None:
                    raise Refusal(CloseCode.UNKNOWN_AVATAR, f"unknown avatar {avatar_id[:64]}")
                avatars.append(a)
                # stored before the Roster that names it goes out (v5 members fetch it)
                await self.manifests.ensure(a.id, a.assets)
            why = await self.directory.token_refusal(info.id, claims.jti, claims.issued_at)
            if why is not None:
                raise Refusal(CloseCode.BAD_TOKEN, why)
            rr = self.rooms.get(info.id)
            if rr is not None and len(rr.room.members) >= rr.room.max_members:
                raise Refusal(CloseCode.ROOM_FULL, f"room full ({rr.room.max_members} members)")
            if self.cluster is not None:  # the whole room, on every node
                limit = min(self.settings.max_members_per_room, info.max_members or 1 << 30)
                n = await self.cluster.count(info.id)
                if n is not None and n >= limit:
                    raise Refusal(CloseCode.ROOM_FULL, f"room full ({limit} members)")
        except BaseException:
            self.counter.release(address)
            raise
        return Ticket(token, claims, info, tuple(avatars), address)

    def release(self, address: str) -> None:
        self.counter.release(address)

    async def join(self, conn: Connection, ticket: Ticket, hello_text: str | None) -> Session:
        """After accept: check the Hello, seat the avatars, send Roster and Snapshot."""
        hello = decode_control(hello_text or "", MAX_CONTROL_SIZE)
        if not isinstance(hello, Hello):
            raise Refusal(CloseCode.PROTOCOL_ERROR, "the first message must be a hello")
        if hello.version not in SUPPORTED_VERSIONS:
            raise Refusal(CloseCode.VERSION_UNSUPPORTED, f"version {hello.version} not spoken")
        if hello.token and hello.token != ticket.token:
            raise Refusal(CloseCode.BAD_TOKEN, "hello token differs from the URL's token")
        for claim in hello.claims:
            if claim.avatar_id not in ticket.claims.avatars:
                raise Refusal(
                    CloseCode.BAD_TOKEN, f"join token does not cover avatar {claim.avatar_id}"
                )
        if self._closing or self.draining is not None:
            raise Refusal(CloseCode.SERVICE_RESTART, self.draining)
        rr = self.rooms.get(ticket.room.id)
        if rr is None:
            self._epoch += 1
            rr = self.rooms[ticket.room.id] = RoomRuntime(self, ticket.room, self._epoch % 127 + 1)
        seats = [(a.id, tuple(sorted(a.assets.items()))) for a in ticket.avatars]
        try:
            if rr.link is not None:  # the room's owner node seats it (cluster.py)
                slots, displaced = await rr.link.join(conn, seats, hello.version)
            else:
                slots, displaced = rr.room.join(conn, seats, hello.version)
        except (RoomError, Refusal):
            self._maybe_drop(rr)
            raise
        self.connections.add(conn)
        self.claims_of[conn] = (rr.room.id, ticket.claims)
        rr.m_members.set(len(rr.room.members))
        session = Session(self, rr, conn, slots, hello.version)
        for a in ticket.avatars:
            self.backplane.publish(
                self.node, rr.room.id, AvatarJoined(a.id, tuple(sorted(a.assets.items())))
            )
        for old in displaced:
            if not isinstance(old, Connection):  # a member on another node
                assert rr.link is not None
                rr.link.displace(old)
                continue
            self.count_close(CloseCode.POLICY_VIOLATION)
            asyncio.get_running_loop().create_task(
                old.close(CloseCode.POLICY_VIOLATION, "avatar taken over by a newer connection")
            )
        rr.catch_up(conn)
        rr.changed()
        return session

    def assets_changed_everywhere(self, avatar_id: str, assets: dict[str, str]) -> int:
        """``assets_changed`` here and on every other node of the cluster (the room's
        owner node, which announces it, may be another). -> rooms told here."""
        self._broadcast({"assets_of": avatar_id, "assets": assets})
        return self.assets_changed(avatar_id, assets)

    def assets_changed(self, avatar_id: str, assets: dict[str, str]) -> int:
        """An avatar's files changed (a saved UV set, a replaced image): every room on
        this node holding it announces its new asset URLs (Room.reassets). -> rooms
        told."""
        told = 0
        pairs = tuple(sorted(assets.items()))
        if any(avatar_id in rr.room.by_avatar for rr in self.rooms.values()):
            self.manifests.ensure_soon(avatar_id, assets)
        for rr in list(self.rooms.values()):
            if rr.link is not None:  # what re-registers its member under a new owner
                rr.link.reassets(avatar_id, pairs)
            if rr.room.reassets(avatar_id, pairs):
                rr.changed()
                told += 1
        return told

    def _broadcast(self, event: dict[str, Any]) -> None:
        """(cluster) tell every other node: ``on_cluster_event`` there."""
        if self.cluster is None:
            return
        self._background(self.cluster.broadcast(event))

    def end_avatar_everywhere(self, avatar_id: str, code: CloseCode, reason: str) -> int:
        """``end_avatar`` here, and on every other node of the cluster (its driver may be
        on any of them). -> connections closed here."""
        self._broadcast({"end_avatar": avatar_id, "code": int(code), "reason": reason})
        return self.end_avatar(avatar_id, code, reason)

    def on_cluster_event(self, event: dict[str, Any]) -> None:
        """Another node's cluster-wide event (cluster.Node.broadcast)."""
        avatar_id = event.get("end_avatar")
        if isinstance(avatar_id, str):
            code = CloseCode(int(event.get("code", CloseCode.AVATAR_DELETED)))
            self.end_avatar(avatar_id, code, str(event.get("reason", "")))
        avatar_id, assets = event.get("assets_of"), event.get("assets")
        if isinstance(avatar_id, str) and isinstance(assets, dict):
            self.assets_changed(avatar_id, {str(k): str(v) for k, v in assets.items()})

    def recheck_avatars(self) -> None:
        """(cluster) After this node was cut off from Redis: the cluster-wide events it
        may have missed (an avatar deleted, its files changed, on another node) are read
        again from the store for every avatar driven here (``_recheck``)."""
        self._background(self._recheck())

    def _background(self, coro: Coroutine[Any, Any, None]) -> None:
        """Run ``coro`` on its own, held in ``_ending`` until it is done (so it is not
        collected half way, and stop() can wait for it)."""
        task = asyncio.get_running_loop().create_task(coro)
        self._ending.add(task)
        task.add_done_callback(self._ending.discard)

    async def _recheck(self) -> None:
        held: dict[str, tuple[tuple[str, str], ...]] = {}
        for rr in list(self.rooms.values()):
            for slot, conn in rr.room.driver.items():
                seat = rr.room.seats.get(slot)
                if isinstance(conn, Connection) and not conn.closed and seat is not None:
                    held[seat.avatar_id] = seat.assets
        gone = 0
        for avatar_id, assets in held.items():
            try:
                info = await self.directory.avatar(avatar_id)
            except Exception as e:  # the store may be briefly unreachable
                log.warning("recheck of avatar %s failed: %s", avatar_id, e)
                continue
            if info is None:
                gone += 1
                self.end_avatar(
                    avatar_id, CloseCode.AVATAR_DELETED, f"avatar {avatar_id} was deleted"
                )
            elif tuple(sorted(info.assets.items())) != assets:
                self.assets_changed(avatar_id, dict(info.assets))
        if held:
            log.info("cluster: rechecked %d avatars after a reconnect; %d gone", len(held), gone)

    def end_avatar(self, avatar_id: str, code: CloseCode, reason: str) -> int:
        """An avatar is gone (deleted): close every connection on this node that drives
        it with ``code`` and ``reason`` (an error message, then the close frame, through
        the same path as any refusal), so its room announces the leave. -> connections
        closed."""
        ended = 0
        for rr in list(self.rooms.values()):
            slot = rr.room.by_avatar.get(avatar_id)
            conn = None if slot is None else rr.room.driver.get(slot)
            if not isinstance(conn, Connection) or conn.closed:
                continue
            r = Refusal(code, reason)
            if conn.proto is not None:  # the endpoint's loop raises it (and counts it)
                conn.proto._refuse(r)
            else:
                self.count_close(code)
                asyncio.get_running_loop().create_task(conn.close(int(code), r.reason))
            ended += 1
        return ended

    def leave(self, session: Session) -> None:
        rr = session.runtime
        conn = session.conn
        self.connections.discard(conn)
        self.claims_of.pop(conn, None)
        member = rr.room.members.get(conn)
        gone = [] if member is None else [session.avatars[s] for s in member.driven]
        rr.room.leave(conn)
        if rr.link is not None:
            rr.link.leave(conn)
        for avatar_id in gone:
            self.backplane.publish(self.node, rr.room.id, AvatarLeft(avatar_id))
        rr.m_members.set(len(rr.room.members))
        rr.changed()
        self._maybe_drop(rr)

    def drop_if_empty(self, rr: RoomRuntime) -> None:
        self._maybe_drop(rr)

    def _maybe_drop(self, rr: RoomRuntime) -> None:
        joining = rr.link is not None and rr.link.joining  # members the owner is seating
        if not rr.room.members and not joining and self.rooms.get(rr.room.id) is rr:
            del self.rooms[rr.room.id]
            rr.close()

    async def refuse(self, conn: Connection, r: Refusal, ticket: Ticket | None = None) -> None:
        """Tell the client why (an error message), then close with the same code. A joined
        client (``ticket``) that broke the rules is failed (RFC 6455 7.1.7: the socket
        closes right after the close frame), and a flooder's token is kept out a while;
        a client refused at the handshake gets the close handshake."""
        joined = ticket is not None
        if ticket is not None and r.close_code == CloseCode.RATE_LIMITED:
            self.penalties.add(ticket.token, time.monotonic())
        if not conn.closed and conn.writable():
            await conn.send_wait([encode_control(ErrorMessage(int(r.close_code), r.reason))])
        await conn.close(int(r.close_code), r.reason, hard=joined)


class WsEndpoint:
    """ASGI endpoint for ``/ws?token=<join token>``."""

    def __init__(self, realtime: Realtime) -> None:
        self.rt = realtime

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "websocket" or (await receive())["type"] != "websocket.connect":
            return
        rt = self.rt
        client = scope.get("client")
        address = str(client[0]) if client else "?"
        ext = scope.get("extensions") or {}
        tick = 1.0 / rt.settings.tick_hz
        conn = Connection(
            send,
            ext.get(PROTOCOL_KEY),
            address,
            lag_limit=rt.settings.max_lag_ticks * tick,
            probe_every=tick,
        )
        token, accept = _join_token(scope)
        accepted = counted = joined = False
        try:
            async with asyncio.timeout(rt.settings.handshake_timeout_s):
                try:
                    ticket = await rt.admit(_headers(scope), address, token)
                except Refusal as r:
                    if not r.deny_status:
                        raise
                    rt.count_close(r.close_code)
                    await _deny(send, r.deny_status, r.reason)
                    return
                counted = True
                await send(accept)
                accepted = True
                hello = await _first_text(receive)
                session = await rt.join(conn, ticket, hello)
                joined = True
            try:
                await self._loop(session, conn, receive)
            finally:
                rt.leave(session)
        except (MienError, ProtocolError, TimeoutError) as exc:
            why = (
                refusal(exc)
                if not isinstance(exc, TimeoutError)
                else Refusal(CloseCode.TRY_AGAIN_LATER, "handshake timed out")
            )
            rt.count_close(why.close_code)
            if why.close_code in (CloseCode.PROTOCOL_ERROR, CloseCode.MESSAGE_TOO_BIG):
                # a bad message: one line, the reason names the problem (no traceback)
                log.info("websocket %s: closed %d %s", address, why.close_code, why.reason)
            if not accepted:
                try:
                    await send(accept)
                except Exception:
                    conn.closed = True
            await rt.refuse(conn, why, ticket if joined else None)
        finally:
            if counted:
                rt.release(address)

    async def _loop(self, session: Session, conn: Connection, receive: Receive) -> None:
        burst = 0
        fast = False
        while True:
            if not fast:
                fast = conn.install(session.feed)
            msg = await receive()
            kind = msg["type"]
            if kind == REFUSAL:
                raise msg["refusal"]
            if kind != "websocket.receive":
                return
            data = msg.get("bytes")
            if data is not None:
                session.feed(data)
            else:
                session.on_text(msg.get("text") or "")
            burst += 1
            # A queue of already-parsed messages is read without suspending: yield now
            # and then so one busy client cannot hold the event loop (and others' p99).
            if burst >= 32:
                burst = 0
                await asyncio.sleep(0)


async def _first_text(receive: Receive) -> str | None:
    """The first message after accept, which SPEC.md says is a JSON Hello."""
    msg = await receive()
    if msg["type"] != "websocket.receive":
        raise Refusal(CloseCode.NORMAL, "closed before hello")
    text = msg.get("text")
    if text is None:
        raise Refusal(CloseCode.PROTOCOL_ERROR, "expected a hello text message first")
    return str(text)


SUBPROTOCOL = "mien"  # the websocket subprotocol mien's clients offer (and the server selects)
TOKEN_SUBPROTOCOL = "mien.token."  # offered beside it: mien.token.<join token>


def _join_token(scope: Scope) -> tuple[str, dict[str, Any]]:
    """The join token: from the subprotocol ``mien.token.<token>`` when the client offered
    one (kept out of URLs, so out of every proxy's access log), else from ``?token=``; and
    the accept message, which selects ``mien`` when it was offered (a browser fails a
    handshake that offered subprotocols and got none back). SPEC.md section 6."""
    offered = [str(p) for p in scope.get("subprotocols") or ()]
    token = next(
        (p[len(TOKEN_SUBPROTOCOL) :] for p in offered if p.startswith(TOKEN_SUBPROTOCOL)), None
    )
    if token is None:
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        token = (query.get("token") or [""])[0]
    accept: dict[str, Any] = {"type": "websocket.accept"}
    if SUBPROTOCOL in offered:
        accept["subprotocol"] = SUBPROTOCOL
    return token, accept


def _headers(scope: Scope) -> dict[str, str]:
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}


async def _deny(send: Send, status: int, reason: str) -> None:
    body = reason.encode()
    await send(
        {
            "type": "websocket.http.response.start",
            "status": status,
            "headers": [(b"content-type", b"text/plain; charset=utf-8")],
        }
    )
    await send({"type": "websocket.http.response.body", "body": body})
