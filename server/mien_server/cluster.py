"""Rooms across nodes on Redis (``MIEN_REDIS_URL``): one owner node per room.

The owner holds the room's lease key (``SET NX PX``, renewed by a check-and-renew
script) and its ``Room`` holds every member of the room, on any node: its own
connections, and a ``RemoteKey`` for each member on another node. The other nodes
(followers) keep a ``Room`` of their own members only (who drives which slot, what they
changed since the last uplink) and send the owner, once per owner frame, their members'
changes as block bytes. The owner flushes one RoomFrame per tick, as a single node does,
writes it to its own members and publishes it once (for the protocol versions its remote
members speak, in one message), fenced by its lease, on the room's down channel; the
followers write those same bytes to their members. Rosters and Snapshots for remote
members travel in the same message (each distinct payload once). See docs/ARCHITECTURE.md
"Rooms across nodes" for why this design and what it costs.

Every message on Redis has a header: the ownership token (a random 64-bit epoch per
ownership), the message number within it, the room's client epoch and frame seq, and the
owner's frame gap. A follower drops messages of retired tokens and numbers it has seen;
a gap or a new token makes it re-register its members (a ``sync``), so they get
Snapshots. The client wire is untouched (its epoch changes with the owner's, 1..127).

Presence: each node writes its members in the room's sorted set scored by expiry (server
time + ``presence_ttl_s``) every ``HEARTBEAT_S``; the owner drops remote members whose
entry expired. The room-full check counts that set; the owner's Room enforces it exactly.

The pub/sub connection is supervised: on any error it is rebuilt with backoff, every
channel resubscribed, and each room resynced (an owner starts a new ownership token and
epoch; a follower re-registers). Redis-py's asyncio pub/sub does not do this itself."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import random
import socket
import struct
import time
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, Protocol

import redis.asyncio as aioredis
from redis.exceptions import RedisError

from mien_protocol import blocks
from mien_protocol.control import MAX_LATENCY_MS
from mien_protocol.errors import CloseCode
from mien_protocol.messages import MOUTH_VERSION

from . import framing
from .errors import Refusal, RoomError
from .framing import Payload
from .room import Room
from .settings import Settings
from .ws import Connection

log = logging.getLogger("mien.cluster")

HEARTBEAT_S = 0.5  # each node writes its members' presence this often
CHECK_S = 0.25  # the owner drops expired remote members this often
RENEW_S = 1.0  # the owner renews its lease this often
UP_DELAY_S = 0.002  # a follower's change waits at most this for others to share its uplink
# a follower aims its uplink to reach the owner this long before the owner's next frame
# is due (so changes made on another node make the owner's next frame, as local ones do).
# Zero: the owner waits for an uplink it expects (UP_WAIT_S), so one aimed at the due
# time costs at most that wait, where a margin costs every follower's change its length
# (3 ms gave a follower's changes +5.2-5.5 ms at p99 over the owner's, 0 gave +0.3-5.3;
# docs/PERFORMANCE.md "Rooms across nodes")
UP_MARGIN_S = 0.0
# the owner's frame waits at most this for an uplink it expects (a node that sent one for
# the previous frame and none yet for this): a change on another node that left a little
# late still makes the frame its node timed it for, instead of the next, a tick later
UP_WAIT_S = 0.004
JOIN_TIMEOUT_S = 3.0  # a member joining on a follower waits this long for the owner
SYNC_RETRY_S = 1.0  # a follower whose members are still not caught up syncs again
UNSENT_MAX = 10_000  # events held back while Redis is away (a few hundred bytes each)
STALL_S = 0.25  # a presence check that took longer saw a stalled Redis: not judged

TAKEN_OVER = "avatar taken over by a newer connection"

DOWN, UP = 1, 2
EVENTS = "mien:events"  # every node's: what all nodes must act on (an avatar deleted)
_DOWN = struct.Struct(">BQIBHI")  # kind, token, n, client epoch, seq, owner gap (us)
_UP = struct.Struct(">BQI")  # kind, owner token addressed, age of the oldest change (us)
_BLOB = struct.Struct(">BI")  # kind (0 binary, 1 text), length
_REC = struct.Struct(">HH")  # slot, block length

# check-and-renew: the lease is extended only by the ownership that holds it
RENEW = """
if redis.call('GET', KEYS[1]) == ARGV[1] then
  return redis.call('PEXPIRE', KEYS[1], ARGV[2])
end
return 0
"""
# take the lease when free; else tell how long it has left and who holds it
ACQUIRE = """
if redis.call('SET', KEYS[1], ARGV[1], 'NX', 'PX', ARGV[2]) then return 'won' end
local v = redis.call('GET', KEYS[1])
if not v then v = '' end
return {redis.call('PTTL', KEYS[1]), v}
"""
# a new ownership token for the lease this node holds (compare-and-set)
REPLACE = """
if redis.call('GET', KEYS[1]) == ARGV[1] then
  redis.call('SET', KEYS[1], ARGV[2], 'PX', ARGV[3])
  return 1
end
return 0
"""
RELEASE = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end
return 0
"""
# the owner's publish, fenced: a node that lost the lease publishes nothing
PUBLISH = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('PUBLISH', ARGV[2], ARGV[3]) end
return -1
"""
# presence, scored by expiry in the server's clock (a paused or sleeping Redis applies it
# when it runs, so the score is never already stale)
HEARTBEAT = """
local t = redis.call('TIME')
local exp = t[1] * 1000 + math.floor(t[2] / 1000) + tonumber(ARGV[1])
for i = 2, #ARGV do redis.call('ZADD', KEYS[1], exp, ARGV[i]) end
redis.call('PEXPIRE', KEYS[1], tonumber(ARGV[1]) * 4)
return exp
"""
LIVE = """
local t = redis.call('TIME')
local now = t[1] * 1000 + math.floor(t[2] / 1000)
redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', now)
return redis.call('ZRANGE', KEYS[1], 0, -1)
"""


class Runtime(Protocol):
    """What this module needs of realtime's RoomRuntime (it imports nothing above it)."""

    room: Room
    rt: Any  # the Realtime: count_close(code), drop_if_empty(runtime), manifests
    tick: float
    gap: float
    last_due: float  # when its last frame was due (the grid the next one keeps to)
    first_change: float | None
    dirty: asyncio.Event
    n_in: int
    n_coalesced: int
    m_members: Any

    def changed(self) -> None: ...

    def changed_at(self, t: float) -> None: ...

    def report_latency(self, now: float) -> None: ...


@dataclass(frozen=True, slots=True)
class RemoteKey:
    """A member on another node, as the owner's Room keys it."""

    node: str
    mid: str


@dataclass(slots=True, eq=False)
class Local:
    """A member on this node: what re-seats it under a new owner."""

    conn: Connection
    mid: str
    version: int
    avatars: list[tuple[str, tuple[tuple[str, str], ...]]]
    slots: dict[str, int] = field(default_factory=dict)  # avatar id -> slot
    live: bool = False  # (follower) it holds the owner's current frame
    lagging: bool = False  # (follower) its socket was full at a frame: resync once it drains
    asked: float = 0.0  # (follower) when its resync went (0: none outstanding)
    state: dict[int, blocks.Parts] = field(default_factory=dict)  # (follower) slot -> state


def _blobs(payloads: list[Payload]) -> bytes:
    out = bytearray(len(payloads).to_bytes(2, "big"))
    for p in payloads:
        data = p if isinstance(p, bytes) else p.encode()
        out += _BLOB.pack(isinstance(p, str), len(data))
        out += data
    return bytes(out)


def _read_blobs(data: bytes, pos: int) -> tuple[list[Payload], int]:
    n = int.from_bytes(data[pos : pos + 2], "big")
    pos += 2
    out: list[Payload] = []
    for _ in range(n):
        text, size = _BLOB.unpack_from(data, pos)
        pos += _BLOB.size
        chunk = data[pos : pos + size]
        out.append(chunk.decode() if text else chunk)
        pos += size
    return out, pos


def encode_down(
    token: int, n: int, epoch: int, seq: int, gap: float, blobs: list[Payload], ctl: dict[str, Any]
) -> bytes:
    head = _DOWN.pack(DOWN, token, n, epoch, seq, min(0xFFFFFFFF, int(gap * 1e6)))
    return head + _blobs(blobs) + (json.dumps(ctl, separators=(",", ":")).encode() if ctl else b"")


def encode_up(token: int, age: float, records: bytes, ctl: dict[str, Any]) -> bytes:
    head = _UP.pack(UP, token, min(0xFFFFFFFF, max(0, int(age * 1e6))))
    return head + len(records).to_bytes(4, "big") + records + json.dumps(ctl).encode()


def record(slot: int, block: bytes) -> bytes:
    return _REC.pack(slot, len(block)) + block


_BACKGROUND: set[asyncio.Task[Any]] = set()


def spawn(coro: Any) -> asyncio.Task[Any]:
    """A background task, referenced until done (the loop keeps only weak references)."""
    task = asyncio.get_running_loop().create_task(coro)
    _BACKGROUND.add(task)
    task.add_done_callback(_BACKGROUND.discard)
    return task


def node_name() -> str:
    host = socket.gethostname().replace("#", "-")[:40]
    return f"{host}-{os.getpid()}-{random.getrandbits(24):06x}"


class Node:
    """This process's link to the other nodes: the Redis clients, the supervised pub/sub
    connection, presence heartbeats, and a ``ClusterRoom`` per room with members here."""

    def __init__(self, s: Settings, url: str, name: str | None = None) -> None:
        self.url = url
        self.name = name or node_name()
        self.lease_ms = int(s.cluster_lease_s * 1000)
        self.presence_ms = int(s.presence_ttl_s * 1000)
        self.redis: Any = aioredis.Redis.from_url(
            url, socket_connect_timeout=1.0, socket_timeout=4.0, health_check_interval=0
        )
        self.scripts = {
            name: self.redis.register_script(src)
            for name, src in (
                ("renew", RENEW),
                ("acquire", ACQUIRE),
                ("replace", REPLACE),
                ("release", RELEASE),
                ("publish", PUBLISH),
                ("heartbeat", HEARTBEAT),
                ("live", LIVE),
            )
        }
        self.rooms: dict[str, ClusterRoom] = {}
        self.channels: dict[bytes, tuple[ClusterRoom, int]] = {}  # channel -> room, kind
        self.ps: Any = None
        self.generation = 0  # pub/sub connections made
        self.connected = asyncio.Event()
        self.tasks: list[asyncio.Task[None]] = []
        self.n_mid = 0
        # counters for /metrics and the bench: messages and bytes this node published
        self.published = 0
        self.published_bytes = 0
        self.reconnects = 0
        # (Realtime) a cluster-wide event from another node, e.g. {"end_avatar": id, ...}
        self.on_event: Callable[[dict[str, Any]], None] | None = None
        # called after pub/sub came back: events sent meanwhile (mien:events) are lost
        self.on_reconnect: Callable[[], None] | None = None
        # events this node could not publish, oldest first, and the task that sends them
        self.unsent: deque[bytes] = deque(maxlen=UNSENT_MAX)
        self.resender: asyncio.Task[None] | None = None

    async def start(self) -> None:
        self.tasks = [
            asyncio.create_task(self._subscriber(), name="mien-cluster-pubsub"),
            asyncio.create_task(self._heartbeat(), name="mien-cluster-heartbeat"),
        ]

    async def stop(self) -> None:
        for cr in list(self.rooms.values()):
            await cr.release()
        if self.resender is not None:
            self.tasks.append(self.resender)
            if self.unsent:
                log.warning("cluster: stopping with %d events unsent", len(self.unsent))
        for t in self.tasks:
            t.cancel()
        for t in self.tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        with contextlib.suppress(Exception):
            await self.redis.aclose()

    def new_mid(self) -> str:
        self.n_mid += 1
        return f"{self.name}#{self.n_mid}"

    def attach(self, rr: Runtime) -> ClusterRoom:
        cr = ClusterRoom(self, rr)
        self.rooms[rr.room.id] = cr
        return cr

    # -- pub/sub ---------------------------------------------------------------------------

    def want(self, channel: bytes, cr: ClusterRoom | None, kind: int = 0) -> None:
        """Subscribe to (``cr`` given) or unsubscribe from ``channel``."""
        if cr is None:
            if self.channels.pop(channel, None) is not None and self.ps is not None:
                spawn(self._call("unsubscribe", channel))
        else:
            had = channel in self.channels
            self.channels[channel] = (cr, kind)
            if not had and self.ps is not None:
                spawn(self._call("subscribe", channel))

    async def _call(self, what: str, channel: bytes) -> None:
        ps = self.ps
        if ps is None:
            return  # the supervisor subscribes to every wanted channel when it reconnects
        try:
            await getattr(ps, what)(channel)
        except (RedisError, OSError) as exc:
            log.warning("cluster: %s %s failed: %s", what, channel, exc)

    async def _subscriber(self) -> None:
        backoff = 0.05
        while True:
            ps = self.redis.pubsub(ignore_subscribe_messages=True)
            try:
                asked = list(self.channels)
                await ps.subscribe(f"mien:node:{self.name}", EVENTS, *asked)
                self.ps = ps
                # channels wanted (or dropped) while that subscribe was on its way: want()
                # saw no connection then and left them to us (a room that took or lost
                # its lease meanwhile, as after a Redis restart; missed, an owner never
                # heard its followers, and they waited on it for good)
                late = [c for c in self.channels if c not in asked]
                dropped = [c for c in asked if c not in self.channels]
                if late:
                    await ps.subscribe(*late)
                if dropped:
                    await ps.unsubscribe(*dropped)
                self.connected.set()
                if self.generation:
                    self.reconnects += 1
                    log.warning("cluster: pub/sub reconnected; resyncing %d rooms", len(self.rooms))
                    for cr in list(self.rooms.values()):
                        cr.resync_all()
                    if self.on_reconnect is not None:
                        self.on_reconnect()
                self.generation += 1
                backoff = 0.05
                while True:
                    msg = await ps.get_message(timeout=1.0)
                    if msg is None or msg.get("type") != "message":
                        continue
                    if msg["channel"] == EVENTS.encode():
                        self._event(msg["data"])
                        continue
                    target = self.channels.get(msg["channel"])
                    if target is None:
                        continue
                    cr, kind = target
                    try:
                        if kind == DOWN:
                            cr.on_down(msg["data"])
                        else:
                            cr.on_up(msg["data"])
                    except Exception:  # a bug: log it, keep reading
                        log.exception("cluster: room %s: bad message", cr.id)
            except asyncio.CancelledError:
                raise
            except (RedisError, OSError) as exc:
                log.warning("cluster: pub/sub lost (%s); reconnecting", exc)
            finally:
                self.ps = None
                self.connected.clear()
                with contextlib.suppress(Exception):
                    await ps.aclose()
            await asyncio.sleep(backoff * (0.5 + random.random()))
            backoff = min(1.0, backoff * 2)

    def _event(self, data: bytes) -> None:
        try:
            event = json.loads(data)
        except ValueError:
            log.warning("cluster: unreadable event (%d bytes)", len(data))
            return
        if not isinstance(event, dict) or event.get("node") == self.name:
            return  # ours: acted on already
        if self.on_event is not None:
            try:
                self.on_event(event)
            except Exception:  # a bug: log it, keep reading
                log.exception("cluster: event %r failed", event)

    async def broadcast(self, event: dict[str, Any]) -> None:
        """Tell every other node (``on_event`` there). Pub/sub is at most once: a node cut
        off from Redis at that moment misses it, and looks again at what it holds when it
        is back (``on_reconnect``: Realtime.recheck_avatars). An event this node could
        not publish (Redis paused, restarting, unreachable) is kept and sent again until
        it goes (``_resend``): the other nodes may never lose their own connection, so
        nothing else would tell them. Events are idempotent (end an avatar's sessions,
        announce its files), so one sent twice does no harm."""
        data = json.dumps({**event, "node": self.name}).encode()
        try:
            await self.publish(EVENTS, data)
        except (RedisError, OSError) as exc:
            log.warning("cluster: event not sent (%s); kept to send again: %s", exc, event)
            if len(self.unsent) == self.unsent.maxlen:
                log.error("cluster: %d events unsent; the oldest is dropped", len(self.unsent))
            self.unsent.append(data)
            if self.resender is None or self.resender.done():
                self.resender = asyncio.create_task(self._resend(), name="mien-cluster-resend")

    async def _resend(self) -> None:
        backoff = 0.1
        while self.unsent:
            await asyncio.sleep(backoff)
            try:
                await self.publish(EVENTS, self.unsent[0])
            except (RedisError, OSError):
                backoff = min(1.0, backoff * 2)
                continue
            self.unsent.popleft()
            backoff = 0.1
            log.info("cluster: an event held back is sent (%d left)", len(self.unsent))

    async def publish(self, channel: str, data: bytes) -> int:
        n = int(await self.redis.publish(channel, data))
        self.published += 1
        self.published_bytes += len(data)
        return n

    async def fenced_publish(self, lease: str, token: str, channel: str, data: bytes) -> int:
        n = int(await self.scripts["publish"](keys=[lease], args=[token, channel, data]))
        if n >= 0:
            self.published += 1
            self.published_bytes += len(data)
        return n

    # -- presence --------------------------------------------------------------------------

    async def _heartbeat(self) -> None:
        loop = asyncio.get_running_loop()
        next_beat = 0.0
        while True:
            try:
                now = loop.time()
                if now >= next_beat:
                    next_beat = now + HEARTBEAT_S
                    await self.beat()
                for cr in list(self.rooms.values()):
                    if cr.owner:
                        await cr.check_presence()
            except asyncio.CancelledError:
                raise
            except (RedisError, OSError) as exc:
                log.debug("cluster: heartbeat failed: %s", exc)
            await asyncio.sleep(CHECK_S)

    async def beat(self) -> None:
        await self.redis.set(f"mien:node:{self.name}", "1", px=self.presence_ms)
        for cr in list(self.rooms.values()):
            await cr.beat()

    async def count(self, room_id: str) -> int | None:
        """Members of the room on every node (None when Redis cannot say now)."""
        try:
            return int(await self.redis.zcard(f"mien:{{{room_id}}}:members"))
        except (RedisError, OSError):
            return None


class ClusterRoom:
    """One room's share of the cluster on this node: its role (owner or follower), the
    lease loop, and both directions of its messages."""

    def __init__(self, node: Node, rr: Runtime) -> None:
        self.node = node
        self.rr = rr
        self.id = rid = rr.room.id
        self.k_lease = f"mien:{{{rid}}}:lease"
        self.k_members = f"mien:{{{rid}}}:members"
        self.ch_down = f"mien:{{{rid}}}:down"
        self.ch_up = f"mien:{{{rid}}}:up"
        self.loop = asyncio.get_running_loop()
        self.owner = False
        self.token = 0  # the current ownership (ours when owner); 0: none known
        self.retired: deque[int] = deque(maxlen=64)
        self.n = 0  # down messages: the last sent (owner) or seen (follower)
        self.ready = asyncio.Event()
        self.locals: dict[Connection, Local] = {}
        self.by_mid: dict[str, Local] = {}
        self.joining: dict[str, asyncio.Future[tuple[int, ...]]] = {}
        # owner: remote members, since when; what the next down message tells nodes
        self.remotes: dict[RemoteKey, float] = {}
        self.ctl: dict[str, Any] = {}
        self.hello = False
        # owner: the nodes whose uplink with changes came since the last frame, and those
        # that sent one for it (expected again: wait_uplinks)
        self.up_since: set[str] = set()
        self.up_before: set[str] = set()
        self.up_came = asyncio.Event()
        # owner: the v4 Latency figures each follower sent (node -> slot -> ms), and
        # whether the next report goes down whole (a node registered members: it may hold
        # none of it)
        self.latency_remote: dict[str, dict[int, int]] = {}
        self.latency_whole = False
        # follower: the owner's last room-wide Latency figures (slot -> ms), and whether
        # ours go up at the next pass whatever moved (a sync: the owner may hold none)
        self.room_latency: dict[int, int] = {}
        self.latency_resend = False
        # follower: resyncs and leaves for the next uplink; when the owner's frame came
        self.up_ctl: dict[str, Any] = {}
        self.frame_at = -1e9
        self.owner_gap = rr.tick
        # the client epoch of the owner's frames, as this follower last passed them on:
        # a takeover must not pick it again (the members hold it)
        self.owner_epoch = 0
        # (follower) when the owner's next frame is due, from when its last went
        self.owner_due = rr.tick
        self.up_at = -1e9
        self.hop = 0.001  # (follower) Redis round trip, smoothed (_send_up): uplink timing
        self.kick = asyncio.Event()
        self._candidate = 0  # the token offered in the last lease attempt
        self.sync_at = -1e9  # when the last sync went
        self.sending: asyncio.Task[None] | None = None
        self.closed = False
        self.task = asyncio.create_task(self._lease(), name=f"mien-cluster-{rid}")

    # -- roles -----------------------------------------------------------------------------

    async def _lease(self) -> None:
        node = self.node
        while not self.closed:
            try:
                if self.owner:
                    ok = await node.scripts["renew"](
                        keys=[self.k_lease], args=[self.lease_value(), node.lease_ms]
                    )
                    if not int(ok):
                        log.warning("cluster: room %s: lease lost", self.id)
                        self.become_follower()
                        continue
                    await asyncio.sleep(RENEW_S)
                    continue
                got = await node.scripts["acquire"](
                    keys=[self.k_lease], args=[self._new_value(), node.lease_ms]
                )
                if got == b"won":
                    self.become_owner()
                    await asyncio.sleep(RENEW_S)
                    continue
                pttl, value = int(got[0]), bytes(got[1]).decode()
                self.follow(value)
                if self.token:
                    self.retry_resyncs()
                await asyncio.sleep(min(0.25, max(0.005, pttl / 1000 + 0.002)))
            except asyncio.CancelledError:
                raise
            except (RedisError, OSError) as exc:
                log.debug("cluster: room %s: lease: %s", self.id, exc)
                await asyncio.sleep(0.1 + 0.1 * random.random())

    def lease_value(self) -> str:
        return f"{self.node.name} {self.token}"

    def _new_value(self) -> str:
        self._candidate = random.getrandbits(63) or 1
        return f"{self.node.name} {self._candidate}"

    def _retire(self) -> None:
        if self.token:
            self.retired.append(self.token)

    def become_owner(self) -> None:
        """This node took the lease: a fresh room (new epoch) with its own members, the
        others re-register when they see the new token."""
        rr = self.rr
        room = rr.room
        self._save_local_state()
        self._retire()
        self.token = self._candidate
        self.owner = True
        self.n = 0
        self.remotes.clear()
        self.ctl = {}
        self.latency_remote.clear()
        self.room_latency = {}
        self.up_since.clear()
        self.up_before.clear()
        room.reset(_new_epoch(room.epoch, self.owner_epoch))
        self._reseat(own=True)
        self.node.want(self.ch_down.encode(), None)
        self.node.want(self.ch_up.encode(), self, UP)
        self.hello = True
        log.info("cluster: room %s: owner (token %x, epoch %d)", self.id, self.token, room.epoch)
        self.ready.set()
        rr.changed()

    def become_follower(self) -> None:
        """This node lost the lease (or never had it): its members wait for the owner."""
        rr = self.rr
        if self.owner:
            self._save_local_state()
            self._retire()
            self.token = 0
        self.owner = False
        self.remotes.clear()
        self.ctl = {}
        self.latency_remote.clear()
        rr.room.reset(rr.room.epoch)
        self._reseat(own=False)
        self.node.want(self.ch_up.encode(), None)
        self.node.want(self.ch_down.encode(), self, DOWN)

    def follow(self, value: str) -> None:
        if self.owner:
            self.become_follower()
        elif self.ch_down.encode() not in self.node.channels:
            self.node.want(self.ch_down.encode(), self, DOWN)
        _, _, tok = value.partition(" ")
        token = int(tok) if tok.isdigit() else 0
        if token and token != self.token and token not in self.retired:
            self.adopt(token, -1)
        self.ready.set()

    def adopt(self, token: int, n: int) -> None:
        """A new owner (seen in the lease or in its first message): register with it."""
        self._retire()
        self.token = token
        self.n = n
        self.send_sync()

    def _save_local_state(self) -> None:
        """Our members' full state, from the room (owner) into ``Local.state``."""
        room = self.rr.room
        if not self.owner:
            for local in self.locals.values():
                self._drain_pending(local)
            return
        for local in self.locals.values():
            member = room.members.get(local.conn)
            if member is None:
                continue
            for slot in member.driven:
                parts = blocks.parts(room.state_block(slot))
                pending = room.pending.get(slot)
                if pending is not None:
                    blocks.overlay(parts, pending)
                local.state[slot] = parts

    def _drain_pending(self, local: Local) -> None:
        room = self.rr.room
        member = room.members.get(local.conn)
        if member is None:
            return
        for slot in member.driven:
            block = room.pending.get(slot)
            if block is not None:
                state = local.state.setdefault(slot, list(blocks.DEFAULT_PARTS))
                blocks.overlay(state, block)

    def _reseat(self, own: bool) -> None:
        """Seat our members again (same slots where free) after ``Room.reset``."""
        room = self.rr.room
        for local in list(self.locals.values()):
            if not own and local.mid in self.joining:
                continue  # not seated yet: the owner seats it (the sync names it)
            try:
                slots, _ = room.join(local.conn, local.avatars, local.version, at=local.slots)
            except RoomError as exc:
                self._close(local, exc.close_code, str(exc))
                continue
            member = room.members[local.conn]
            local.slots = {room.seats[s].avatar_id: s for s in member.driven}
            local.live = False
            fut = self.joining.pop(local.mid, None)
            if fut is not None and not fut.done():
                fut.set_result(slots)
            if own:
                for slot in member.driven:
                    state = local.state.get(slot)
                    if state is not None:
                        room.update_block(local.conn, slot, blocks.join(state))
                local.state.clear()

    def _reslot(self, local: Local, seats: dict[str, int]) -> None:
        """(follower) the owner seated our member at other slots than it had here (a
        re-registration under a new owner): seat it here the same way."""
        room = self.rr.room
        if local.conn not in room.members:
            return
        room.leave(local.conn)
        try:
            room.join(local.conn, local.avatars, local.version, at=seats)
        except RoomError as exc:
            self._close(local, exc.close_code, str(exc))
            return
        held = local.state
        local.state = {
            seats[a]: held[old] for a, old in local.slots.items() if old in held and a in seats
        }
        local.slots = seats

    def resync_all(self) -> None:
        """The pub/sub connection came back: messages may be lost. An owner starts a new
        ownership (token and epoch: every member resyncs); a follower re-registers."""
        if self.owner:
            spawn(self._new_ownership())
        else:
            for local in self.locals.values():
                local.live = False
            if self.token:
                self.send_sync()

    async def _new_ownership(self) -> None:
        token = random.getrandbits(63) or 1
        try:
            ok = await self.node.scripts["replace"](
                keys=[self.k_lease],
                args=[self.lease_value(), f"{self.node.name} {token}", self.node.lease_ms],
            )
        except (RedisError, OSError):
            ok = 0
        if not self.owner:
            return
        if not int(ok):
            self.become_follower()
            return
        self._retire()
        self.token = token
        self.n = 0
        room = self.rr.room
        room.new_epoch(_new_epoch(room.epoch))
        self.hello = True
        self.rr.changed()

    # -- members on this node -----------------------------------------------------------

    async def join(
        self,
        conn: Connection,
        avatars: list[tuple[str, tuple[tuple[str, str], ...]]],
        version: int,
    ) -> tuple[tuple[int, ...], list[Hashable]]:
        """Seat a member of this node: at once as owner; as follower once the owner
        has (the owner's Room decides slots and fullness). Raises Refusal."""
        try:
            async with asyncio.timeout(JOIN_TIMEOUT_S):
                await self.ready.wait()
        except TimeoutError:
            raise Refusal(CloseCode.TRY_AGAIN_LATER, "the room's owner node is not known") from None
        local = Local(conn, self.node.new_mid(), version, avatars)
        room = self.rr.room
        if self.owner:
            slots, displaced = room.join(conn, avatars, version)
            self._register(local, slots)
            spawn(self._beat_now())
            return slots, displaced
        fut: asyncio.Future[tuple[int, ...]] = self.loop.create_future()
        self.joining[local.mid] = fut
        self.locals[conn] = local
        self.by_mid[local.mid] = local
        try:
            await self._beat_now()  # presence first: the owner's check must see it
            self._up_join(local)
            async with asyncio.timeout(JOIN_TIMEOUT_S):
                slots = await fut
        except TimeoutError:
            self._forget(local)
            raise Refusal(CloseCode.TRY_AGAIN_LATER, "the room's owner did not answer") from None
        except BaseException:
            self._forget(local)
            raise
        finally:
            self.joining.pop(local.mid, None)
        if conn not in room.members:  # (else seated meanwhile when we became owner)
            slots, _ = room.join(conn, avatars, version, at=local.slots)
        local.slots = {room.seats[s].avatar_id: s for s in slots}
        return slots, []

    def _register(self, local: Local, slots: tuple[int, ...]) -> None:
        room = self.rr.room
        local.slots = {room.seats[s].avatar_id: s for s in slots}
        self.locals[local.conn] = local
        self.by_mid[local.mid] = local

    def _forget(self, local: Local) -> None:
        self.locals.pop(local.conn, None)
        self.by_mid.pop(local.mid, None)
        spawn(self._zrem(local.mid))

    async def beat(self) -> None:
        """Write our members' presence (scored by expiry)."""
        mids = [m.mid for m in self.locals.values()]
        if mids:
            await self.node.scripts["heartbeat"](
                keys=[self.k_members], args=[self.node.presence_ms, *mids]
            )

    async def _beat_now(self) -> None:
        mids = [m.mid for m in self.locals.values()]
        if mids:
            with contextlib.suppress(RedisError, OSError):
                await self.node.scripts["heartbeat"](
                    keys=[self.k_members], args=[self.node.presence_ms, *mids]
                )

    async def _zrem(self, mid: str) -> None:
        with contextlib.suppress(RedisError, OSError):
            await self.node.redis.zrem(self.k_members, mid)

    def leave(self, conn: Connection) -> None:
        """Our member left (``Room.leave`` is done by the caller)."""
        local = self.locals.get(conn)
        if local is None:
            return
        self._forget(local)
        if not self.owner:
            self.up_ctl.setdefault("leave", []).append(local.mid)
            self.rr.changed()

    def resync(self, conn: Connection) -> None:
        """(follower) our member asked for a Snapshot: the owner sends one."""
        local = self.locals.get(conn)
        if local is not None:
            local.live = False
            self._ask(local)

    def _ask(self, local: Local) -> None:
        """(follower) ask the owner for ``local``'s catch-up (a Snapshot) in the next
        uplink."""
        local.lagging = False
        local.asked = self.loop.time()
        self.up_ctl.setdefault("resync", []).append(local.mid)
        self.rr.changed()

    def retry_resyncs(self) -> None:
        """(follower) members whose catch-up has not come within SYNC_RETRY_S ask again
        (the uplink or the answer was lost; an owner that does not know a member says
        so, and it joins again). Only those members: the others keep their frames."""
        now = self.loop.time()
        for local in self.locals.values():
            late = local.asked and now - local.asked > SYNC_RETRY_S
            if late and not local.live and local.mid not in self.joining:
                self._ask(local)

    def reassets(self, avatar_id: str, assets: tuple[tuple[str, str], ...]) -> None:
        """Our member's avatar has new files: a re-registration names the new URLs."""
        for local in self.locals.values():
            local.avatars = [(a, assets if a == avatar_id else x) for a, x in local.avatars]

    def displace(self, key: Hashable) -> None:
        """(owner) a member on another node lost its avatar to a newer connection."""
        if isinstance(key, RemoteKey):
            closes = self.ctl.setdefault("close", {})
            closes[key.mid] = [int(CloseCode.POLICY_VIOLATION), TAKEN_OVER]

    def _close(self, local: Local, code: int, reason: str) -> None:
        self.rt_close(local.conn, code, reason)

    def rt_close(self, conn: Connection, code: int, reason: str) -> None:
        self.rr.rt.count_close(code)
        spawn(conn.close(code, reason))

    # -- follower: uplink --------------------------------------------------------------------

    def _up_join(self, local: Local) -> None:
        local.asked = self.loop.time()  # its catch-up is awaited from here (retry_resyncs)
        self.up_ctl.setdefault("join", []).append(self._describe(local))
        self.rr.changed()
        self.kick.set()

    def _describe(self, local: Local) -> dict[str, Any]:
        return {
            "mid": local.mid,
            "v": local.version,
            "av": [[a, [list(x) for x in assets]] for a, assets in local.avatars],
            "at": local.slots,
        }

    def send_sync(self) -> None:
        """Register every member of this node with the owner (a new owner, or messages
        lost): it seats the unknown ones, resyncs the known ones, drops the gone ones."""
        now = self.loop.time()
        for local in self.locals.values():
            local.live = False
            local.lagging = False
            local.asked = now
            self._drain_pending(local)
        self.rr.room.pending.clear()
        self.sync_at = now
        self.latency_resend = True
        self.up_ctl["sync"] = [self._describe(m) for m in self.locals.values()]
        self.up_ctl.pop("join", None)
        self.up_ctl.pop("resync", None)
        self.rr.changed()
        self.kick.set()

    def up_due(self, first: float) -> float:
        """When the uplink holding changes since ``first`` goes: shortly after the
        change, but timed to reach the owner just before its next frame, and at most one
        uplink per owner frame."""
        gap = self.owner_gap
        # the owner's next frame is due ``owner_due`` after its last went (on its grid: a
        # frame it sent late, waiting for an uplink or busy, does not move the next one);
        # frame_at is when that frame reached us, a Redis hop after it went, and the
        # uplink takes another: aim that much earlier (at most half a gap)
        target = self.frame_at + self.owner_due - min(gap / 2, UP_MARGIN_S + 2 * self.hop)
        if self.up_at > self.frame_at:  # sent since the last frame: wait for the next
            target += gap
        if self.up_ctl:
            return first
        return max(first + UP_DELAY_S, target)

    async def follower_step(self) -> None:
        rr = self.rr
        loop = self.loop
        while True:
            if self.sending is not None and not self.sending.done():
                await asyncio.wait([self.sending])  # no queue behind a stalled Redis
            first = rr.first_change if rr.first_change is not None else loop.time()
            wait = self.up_due(first) - loop.time()
            if wait <= 0 or self.owner:
                break
            self.kick.clear()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(wait):
                    await self.kick.wait()
        if self.owner:
            return
        rr.dirty.clear()
        began = rr.first_change
        rr.first_change = None
        self.uplink(0.0 if began is None else loop.time() - began)

    def uplink(self, age: float) -> None:
        if not self.token:
            self.up_ctl.pop("join", None)  # the sync to the next owner carries them
            return
        room = self.rr.room
        pending = room.pending
        out = bytearray()
        sync = "sync" in self.up_ctl
        if sync:  # full state of every member
            for local in self.locals.values():
                for slot, state in local.state.items():
                    out += record(slot, blocks.join(state))
        elif pending:
            by_conn = self.locals
            for slot, block in pending.items():
                key = room.driver.get(slot)
                holder = by_conn.get(key) if isinstance(key, Connection) else None
                if holder is not None:
                    held = holder.state.get(slot)
                    if held is None:
                        held = holder.state[slot] = list(blocks.DEFAULT_PARTS)
                    blocks.overlay(held, block)
                    out += record(slot, block)
        pending.clear()
        ctl = self.up_ctl
        if not out and not ctl:
            return
        ctl["node"] = self.node.name
        self.up_ctl = {}
        data = encode_up(self.token, age, bytes(out), ctl)
        self.up_at = self.loop.time()
        self.sending = self.loop.create_task(self._send_up(data))

    async def _send_up(self, data: bytes) -> None:
        t0 = self.loop.time()
        try:
            await self.node.publish(self.ch_up, data)
        except (RedisError, OSError) as exc:
            log.debug("cluster: room %s: uplink lost: %s", self.id, exc)
            return
        # the Redis round trip, up at once, down slowly (a busy moment is remembered)
        rtt = min(0.05, self.loop.time() - t0)
        self.hop = rtt if rtt > self.hop else 0.95 * self.hop + 0.05 * rtt

    # -- follower: the owner's messages ------------------------------------------------------

    def on_down(self, data: bytes) -> None:
        if self.owner or self.closed:
            return
        _, token, n, epoch, _seq, gap_us = _DOWN.unpack_from(data, 0)
        if token in self.retired:
            return  # a stale owner's message: never applied
        if token != self.token:
            self.adopt(token, n - 1)
        elif n <= self.n:
            return  # seen already
        elif self.n >= 0 and n != self.n + 1:  # a message lost: resync our members
            log.warning("cluster: room %s: message %d after %d; resyncing", self.id, n, self.n)
            self.send_sync()
        self.n = n
        self.owner_epoch = epoch
        self.frame_at = self.loop.time()
        self.owner_gap = gap_us / 1e6 or self.rr.tick
        self.kick.set()
        payloads, pos = _read_blobs(data, _DOWN.size)
        ctl: dict[str, Any] = json.loads(data[pos:]) if pos < len(data) else {}
        due = ctl.get("due")  # us from this frame to the owner's next (older owners: none)
        self.owner_due = due / 1e6 if isinstance(due, int) and due >= 0 else self.owner_gap
        for mid, seats in ctl.get("seated", {}).items():
            local = self.by_mid.get(mid)
            if local is None:
                continue
            fut = self.joining.get(mid)
            if fut is not None and not fut.done():
                local.slots = dict(seats)
                fut.set_result(tuple(sorted(seats.values())))
            elif local.slots != seats:
                self._reslot(local, dict(seats))
        for mid, (code, reason) in ctl.get("refused", {}).items():
            fut = self.joining.get(mid)
            if fut is not None and not fut.done():
                fut.set_exception(Refusal(CloseCode(code), reason))
        for mid, (code, reason) in ctl.get("close", {}).items():
            local = self.by_mid.get(mid)
            if local is not None:
                self._close(local, code, reason)
        for mid in ctl.get("unknown", ()):  # the owner lost it (e.g. presence expired)
            local = self.by_mid.get(mid)
            if local is not None and mid not in self.joining:
                local.asked = self.loop.time()
                self._up_join(local)
        catchups: dict[str, list[Any]] = ctl.get("cu", {})
        frames: dict[str, int] = ctl.get("f", {})
        framed: dict[int, bytes] = {}
        for local in self.locals.values():
            conn = local.conn
            refs = catchups.get(local.mid)
            if refs is not None:
                out = [_catchup(payloads, r) for r in refs]
                if not local.live and not any(_is_snapshot(p) for p in out):
                    # it missed frames here and the owner does not know yet: its Roster
                    # now, and no frame until the Snapshot its resync brings
                    conn.send([p for p in out if isinstance(p, str)])
                    continue
                conn.send(out)
                if any(_is_snapshot(p) for p in out) or local.live:
                    local.live = True
                    local.asked = 0.0
                continue
            if not local.live:
                # its socket was full at an earlier frame: once it drains, a Snapshot (as
                # a LAGGING member on one node gets), asked for once, not every frame
                if local.lagging and conn.writable():
                    self._ask(local)
                continue
            i = frames.get(str(local.version))
            if i is None:
                continue
            if not conn.writable():  # skipped: a Snapshot later, never a backlog
                local.live = False
                local.lagging = True
                continue
            if conn.transport is None:
                conn.send([payloads[i]])
                continue
            f = framed.get(i)
            if f is None:
                f = framed[i] = framing.message(payloads[i])
            conn.send_framed(f)
        if "lat" in ctl:  # the owner's report pass (None: no figure moved)
            lat = ctl["lat"]
            if lat is not None:
                self.room_latency = {int(s): int(v) for s, v in lat.items()}
            self.rr.report_latency(self.loop.time())

    # -- owner: the followers' messages ----------------------------------------------------

    def on_up(self, data: bytes) -> None:
        if not self.owner or self.closed:
            return
        _, token, age_us = _UP.unpack_from(data, 0)
        size = int.from_bytes(data[_UP.size : _UP.size + 4], "big")
        pos = _UP.size + 4
        records = data[pos : pos + size]
        ctl: dict[str, Any] = json.loads(data[pos + size :])
        node = str(ctl.get("node", ""))
        if token != self.token and "sync" not in ctl:
            return  # for an ownership that is over: the node syncs with us when it sees us
        rr = self.rr
        room = rr.room
        for mid in ctl.get("leave", ()):
            self._leave_remote(RemoteKey(node, mid))
        if "sync" in ctl or "join" in ctl:
            self.latency_whole = True  # that node may hold no report yet
        if "sync" in ctl:
            listed = set()
            for rec in ctl["sync"]:
                key = RemoteKey(node, rec["mid"])
                listed.add(key)
                if key in room.members:
                    room.resync(key)
                else:
                    self._join_remote(key, rec)
            for key in [k for k in self.remotes if k.node == node and k not in listed]:
                self._leave_remote(key)
        for rec in ctl.get("join", ()):
            self._join_remote(RemoteKey(node, rec["mid"]), rec)
        for mid in ctl.get("resync", ()):
            key = RemoteKey(node, mid)
            if key in room.members:
                room.resync(key)
            else:  # not (or no longer) seated here: its node registers it again
                self.ctl.setdefault("unknown", []).append(mid)
                rr.changed()
        lat = ctl.get("lat")
        if isinstance(lat, dict):  # that node's drivers' round trips, all of them
            cap = MAX_LATENCY_MS
            self.latency_remote[node] = {int(s): max(0, min(cap, int(v))) for s, v in lat.items()}
        pos = 0
        driver = room.driver
        merged = 0
        while pos < len(records):
            slot, size = _REC.unpack_from(records, pos)
            pos += _REC.size
            driving = driver.get(slot)
            if isinstance(driving, RemoteKey) and driving.node == node:
                if room.update_block(driving, slot, records[pos : pos + size]):
                    rr.n_coalesced += 1
                merged += 1
            pos += size
        rr.n_in += len(data)
        if merged:
            self.up_since.add(node)
            self.up_came.set()
        if merged or ctl:
            rr.changed_at(self.loop.time() - age_us / 1e6)

    def _join_remote(self, key: RemoteKey, rec: dict[str, Any]) -> None:
        rr = self.rr
        room = rr.room
        avatars = [(str(a), tuple((str(k), str(v)) for k, v in assets)) for a, assets in rec["av"]]
        try:
            slots, displaced = room.join(key, avatars, int(rec["v"]), at=rec.get("at") or None)
        except RoomError as exc:
            self.ctl.setdefault("refused", {})[key.mid] = [int(exc.close_code), str(exc)]
            rr.changed()
            return
        self.remotes[key] = self.loop.time()
        self.ctl.setdefault("seated", {})[key.mid] = {room.seats[s].avatar_id: s for s in slots}
        for avatar_id, assets in avatars:  # our Rosters name their manifests (v5)
            rr.rt.manifests.ensure_soon(avatar_id, dict(assets))
        for old in displaced:
            if isinstance(old, Connection):
                self.rt_close(old, CloseCode.POLICY_VIOLATION, TAKEN_OVER)
            else:
                self.displace(old)
        rr.m_members.set(len(room.members))
        rr.changed()

    def _leave_remote(self, key: RemoteKey) -> None:
        rr = self.rr
        if self.remotes.pop(key, None) is None and key not in rr.room.members:
            return
        rr.room.leave(key)
        if key.node in self.latency_remote and not any(k.node == key.node for k in self.remotes):
            del self.latency_remote[key.node]  # its last member here left
        rr.m_members.set(len(rr.room.members))
        rr.changed()
        rr.rt.drop_if_empty(rr)

    async def check_presence(self) -> None:
        """(owner) drop remote members whose presence expired (their node died)."""
        if not self.remotes:
            return
        t0 = self.loop.time()
        live = await self.node.scripts["live"](keys=[self.k_members])
        t1 = self.loop.time()
        if t1 - t0 > STALL_S or not self.owner:
            return  # Redis stalled: the scores may not hold the nodes' latest beats
        alive = {bytes(m).decode() for m in live}
        grace = self.node.presence_ms / 1000
        for key, since in list(self.remotes.items()):
            if key.mid not in alive and t1 - since > grace:
                log.info("cluster: room %s: %s gone (presence expired)", self.id, key.mid)
                self._leave_remote(key)
                # its node may be alive, only late (stopped, starved, its first heartbeat
                # after a Redis restart slow to come): told, it registers the member again
                # (on_down "unknown"; _leave_remote marked the room changed, so the next
                # down message goes); a dead node hears nothing and nothing comes back
                self.ctl.setdefault("unknown", []).append(key.mid)

    # -- owner: the frame ----------------------------------------------------------------------

    def busy(self) -> bool:
        return self.sending is not None and not self.sending.done()

    async def wait_uplinks(self) -> None:
        """(owner, a frame due) wait UP_WAIT_S at most for the uplinks of the nodes that
        sent one for the previous frame and none yet for this one."""
        loop = self.loop
        deadline = loop.time() + UP_WAIT_S
        while self.owner and not self.up_before <= self.up_since:
            wait = deadline - loop.time()
            if wait <= 0:
                return
            self.up_came.clear()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(wait):
                    await self.up_came.wait()

    async def wait_sent(self) -> None:
        if self.sending is not None and not self.sending.done():
            await asyncio.wait([self.sending])

    def deliver_remote(self, flush: Any) -> None:
        """(owner) after a flush: the frame for the versions our remote members speak,
        their catch-ups, and what nodes must know, in one fenced publish."""
        if flush is not None:  # a frame went: who sent for it is expected for the next
            self.up_before, self.up_since = self.up_since, set()
        room = self.rr.room
        members = room.members
        route = room.route
        blobs: list[Payload] = []
        index: dict[int, int] = {}

        def ref(p: Payload) -> int:
            i = index.get(id(p))
            if i is None:
                i = index[id(p)] = len(blobs)
                blobs.append(p)
            return i

        versions: set[int] = set()
        cu: dict[str, list[Any]] = {}
        parts = room.roster_parts
        for key in self.remotes:
            member = members.get(key)
            if member is None:
                continue
            payloads = route(member, flush, True)
            if payloads is None:
                versions.add(member.version)
            elif payloads:
                refs: list[Any] = []
                for p in payloads:
                    split = parts(member, p)
                    # a Roster with its driven slots: the shared base once, the slots here
                    refs.append(ref(p) if split is None else [ref(split[0]), split[1]])
                cu[key.mid] = refs
        ctl: dict[str, Any] = dict(self.ctl)
        self.ctl = {}
        if flush is not None and versions:
            ctl["f"] = {str(v): ref(flush.frame_for(v)) for v in sorted(versions)}
        if cu:
            ctl["cu"] = cu
        if not ctl and not self.hello:
            return
        if flush is not None:  # when the next frame is due, for the followers' uplinks
            rr = self.rr
            ctl["due"] = int(max(0.0, rr.last_due + rr.gap - self.loop.time()) * 1e6)
        self.hello = False
        self.n += 1
        seq = flush.seq if flush is not None else room.seq
        data = encode_down(self.token, self.n, room.epoch, seq, self.rr.gap, blobs, ctl)
        self.sending = self.loop.create_task(self._send_down(data, self.token))

    async def _send_down(self, data: bytes, token: int) -> None:
        try:
            n = await self.node.fenced_publish(
                self.k_lease, f"{self.node.name} {token}", self.ch_down, data
            )
        except (RedisError, OSError) as exc:
            log.debug("cluster: room %s: publish lost: %s", self.id, exc)
            return
        if n < 0 and self.owner and token == self.token:
            log.warning("cluster: room %s: publish refused (lease lost)", self.id)
            self.become_follower()

    # -- v4 Latency reports (RoomRuntime.report_latency) --------------------------------------

    def remote_latency(self) -> dict[int, int]:
        """(owner) the round trips the followers sent, for the slots each still drives
        here (the others are dropped)."""
        driver = self.rr.room.driver
        out: dict[int, int] = {}
        for node, figures in list(self.latency_remote.items()):
            kept = {}
            for slot, ms in figures.items():
                key = driver.get(slot)
                if isinstance(key, RemoteKey) and key.node == node:
                    kept[slot] = ms
            if len(kept) != len(figures):
                self.latency_remote[node] = kept
            out.update(kept)
        return out

    def publish_latency(self, figures: dict[int, int], moved: bool) -> None:
        """(owner) after a report pass, in the next down message: the pass itself, when
        the followers send their drivers' figures and tell their members, and with it
        the room-wide figures when they moved (or a node may hold none) and a remote
        member speaks v4 (``None``: nothing to tell). Nothing when no member is remote."""
        if not self.remotes:
            return
        members = self.rr.room.members
        v4 = any(
            (m := members.get(key)) is not None and m.version >= MOUTH_VERSION
            for key in self.remotes
        )
        whole = v4 and (moved or self.latency_whole)
        if whole:
            self.latency_whole = False
        self.ctl["lat"] = {str(s): v for s, v in figures.items()} if whole else None
        self.rr.changed()

    def send_latency(self, figures: dict[int, int]) -> None:
        """(follower) our drivers' round trips, all of them, to the owner in the next
        uplink (at a report pass, when one moved, a slot went, or after a sync)."""
        self.latency_resend = False
        self.up_ctl["lat"] = {str(s): v for s, v in figures.items()}
        self.rr.changed()
        self.kick.set()

    def live_v4(self) -> list[Connection]:
        """(follower) our v4 members that hold the owner's Roster and frames: the ones a
        report pass tells."""
        return [
            local.conn
            for local in self.locals.values()
            if local.live and local.version >= MOUTH_VERSION
        ]

    # -- end -----------------------------------------------------------------------------------

    def close(self) -> None:
        """The room has no member here any more."""
        self.closed = True
        self.task.cancel()
        self.node.want(self.ch_down.encode(), None)
        self.node.want(self.ch_up.encode(), None)
        if self.node.rooms.get(self.id) is self:
            del self.node.rooms[self.id]
        if self.owner:
            spawn(self.release())

    async def release(self) -> None:
        if self.owner:
            self.owner = False
            with contextlib.suppress(RedisError, OSError):
                await self.node.scripts["release"](keys=[self.k_lease], args=[self.lease_value()])
        mids = [m.mid for m in self.locals.values()]
        if mids:
            with contextlib.suppress(RedisError, OSError):
                await self.node.redis.zrem(self.k_members, *mids)


def _catchup(payloads: list[Payload], ref: Any) -> Payload:
    """One catch-up payload: an index into the message's blobs, or ``[index, slots]`` for
    a Roster whose base is shared and whose driven slots are spliced in here (as
    Room.roster_for does)."""
    if isinstance(ref, int):
        return payloads[ref]
    base = payloads[int(ref[0])]
    assert isinstance(base, str)
    return base.replace('"driven":[]', f'"driven":[{ref[1]}]', 1)


def _is_snapshot(p: Payload) -> bool:
    return isinstance(p, bytes) and p[:1] == b"\x01"  # MessageKind.SNAPSHOT (SPEC.md 5)


def _new_epoch(*old: int) -> int:
    """A client epoch (1..127, one varint byte) that is none of ``old``: the room's own
    and, on a takeover, the one the previous owner's frames carried, which the members
    still hold (a follower's own Room never sees it)."""
    return random.choice([e for e in range(1, 128) if e not in old])


def now_ms() -> int:
    return int(time.time() * 1000)


class NaiveBackplane:
    """The naive design, kept runnable to measure against (``MIEN_CLUSTER_DESIGN=naive``,
    bench/cluster_bench.py): backplane.py's "every node publishes", on Redis. Each node
    runs its own Room (its own slots, epoch and frames) and publishes every event, each
    state update as its own message, on the room's channel; every other node applies it
    and encodes its own frames. A node new to a room asks the others to announce their
    avatars again (what it missed). No owner, no presence, no fencing: for figures only."""

    def __init__(self, url: str, name: str | None = None) -> None:
        self.name = name or node_name()
        self.redis: Any = aioredis.Redis.from_url(url, socket_connect_timeout=1.0)
        self.handlers: dict[str, Any] = {}
        self.queue: list[tuple[str, bytes]] = []
        self.wake = asyncio.Event()
        # what this node announced per room: avatar id -> (assets, latest state block)
        self.mine: dict[str, dict[str, tuple[tuple[tuple[str, str], ...], bytes]]] = {}
        self.tasks: list[asyncio.Task[None]] = []
        self.ps: Any = None

    async def start(self) -> None:
        self.ps = self.redis.pubsub(ignore_subscribe_messages=True)
        await self.ps.subscribe(f"mien:naive-node:{self.name}")
        self.tasks = [asyncio.create_task(self._read()), asyncio.create_task(self._write())]

    async def stop(self) -> None:
        for t in self.tasks:
            t.cancel()
        for t in self.tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        with contextlib.suppress(Exception):
            await self.redis.aclose()

    def _send(self, room: str, kind: bytes, avatar: str, body: bytes) -> None:
        head = kind + len(self.name).to_bytes(1, "big") + self.name.encode()
        data = head + len(avatar).to_bytes(1, "big") + avatar.encode() + body
        self.queue.append((f"mien:naive:{{{room}}}", data))
        self.wake.set()

    def publish(self, node: str, room: str, event: Any) -> None:
        from .backplane import AvatarJoined, AvatarLeft, AvatarState

        mine = self.mine.setdefault(room, {})
        if isinstance(event, AvatarState):
            block = blocks.block_of(event.fields)
            held = mine.get(event.avatar_id)
            if held is not None:
                mine[event.avatar_id] = (held[0], blocks.merge(held[1], block))
            self._send(room, b"S", event.avatar_id, block)
        elif isinstance(event, AvatarJoined):
            mine[event.avatar_id] = (event.assets, blocks.DEFAULT_BLOCK)
            self._send(room, b"J", event.avatar_id, json.dumps(event.assets).encode())
        elif isinstance(event, AvatarLeft):
            mine.pop(event.avatar_id, None)
            self._send(room, b"L", event.avatar_id, b"")

    def has_peers(self, node: str, room: str) -> bool:
        return room in self.handlers

    def subscribe(self, node: str, room: str, handler: Any) -> Any:
        self.handlers[room] = handler
        channel = f"mien:naive:{{{room}}}"
        spawn(self._join(room, channel))

        def unsubscribe() -> None:
            if self.handlers.get(room) is handler:
                del self.handlers[room]
                self.mine.pop(room, None)
                spawn(self.ps.unsubscribe(channel))

        return unsubscribe

    async def _join(self, room: str, channel: str) -> None:
        await self.ps.subscribe(channel)
        self._send(room, b"H", "-", b"")  # the others announce their avatars again

    async def _write(self) -> None:
        while True:
            await self.wake.wait()
            self.wake.clear()
            batch, self.queue = self.queue, []
            if batch:  # one PUBLISH per event, pipelined
                async with self.redis.pipeline(transaction=False) as pipe:
                    for channel, data in batch:
                        pipe.publish(channel, data)
                    with contextlib.suppress(RedisError, OSError):
                        await pipe.execute()

    async def _read(self) -> None:
        from .backplane import AvatarJoined, AvatarLeft, AvatarState

        while True:
            msg = await self.ps.get_message(timeout=1.0)
            if msg is None or msg.get("type") != "message":
                continue
            data: bytes = msg["data"]
            kind = data[:1]
            n = data[1]
            sender = data[2 : 2 + n].decode()
            pos = 2 + n
            m = data[pos]
            avatar = data[pos + 1 : pos + 1 + m].decode()
            body = data[pos + 1 + m :]
            if sender == self.name:
                continue
            room = msg["channel"].decode()[len("mien:naive:{") : -1]
            handler = self.handlers.get(room)
            if handler is None:
                continue
            if kind == b"S":
                handler(AvatarState(avatar, blocks.fields_of(body)))
            elif kind == b"J":
                assets = tuple((str(k), str(v)) for k, v in json.loads(body))
                handler(AvatarJoined(avatar, assets))
            elif kind == b"L":
                handler(AvatarLeft(avatar))
            elif kind == b"H":
                for a, (assets, block) in self.mine.get(room, {}).items():
                    self._send(room, b"J", a, json.dumps(assets).encode())
                    self._send(room, b"S", a, block)
