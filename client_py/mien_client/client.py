"""``RoomClient``: the websocket shell of a room member. It mints a join token over REST,
connects, says Hello (claiming its avatars), and feeds every message into a ``RoomView``
(sans-I/O: roster, snapshot, frames, gap detection); on a gap it sends one
SnapshotRequest. It speaks protocol v5, whose Rosters name each member's asset manifest:
before a Roster or RosterUpdate is applied, the manifests it names that are new to the
client are fetched (``Api.manifest``: once per URL, through the asset cache), so the view
holds every member's {file name: URL} map as with v1-v4. It sends state updates for the
avatars it drives, only the fields that changed (``Outbox``), coalescing calls made in the
same instant into one message. When the connection drops it reconnects with exponential
backoff (with jitter), mints a fresh token, and re-sends each driven avatar's full state;
close codes that no retry can fix (bad token, unknown room or avatar, taken over, version)
end it with ``JoinRefused``.

    async with RoomClient(api, access, [creds]) as c:   # joined, roster + snapshot in
        c.set_state(creds.avatar_id, Fields(gaze=(0.3, 0.0)))
        await asyncio.sleep(1)                          # c.view follows the room
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from types import TracebackType

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus
from websockets.typing import Subprotocol

from mien_client.access import RoomAccess
from mien_client.errors import ClientError, ConnectionFailed, JoinRefused
from mien_client.rest import Api, Credentials
from mien_client.view import Outbox, Outcome, RoomView
from mien_protocol.codec import PROTOCOL_VERSION, decode, decode_control, encode, encode_control
from mien_protocol.errors import CloseCode, ProtocolError
from mien_protocol.messages import (
    Claim,
    ControlMessage,
    ErrorMessage,
    Fields,
    Hello,
    Latency,
    Ping,
    Pong,
    RoomFrame,
    Roster,
    RosterUpdate,
    Snapshot,
    SnapshotRequest,
    StateUpdate,
)

log = logging.getLogger("mien.client")

#: Close codes after which reconnecting cannot help.
FATAL_CODES = frozenset(
    {
        CloseCode.BAD_TOKEN,
        CloseCode.UNKNOWN_ROOM,
        CloseCode.UNKNOWN_AVATAR,
        CloseCode.AVATAR_DELETED,
        CloseCode.POLICY_VIOLATION,
        CloseCode.MESSAGE_TOO_BIG,
        CloseCode.PROTOCOL_ERROR,
        CloseCode.VERSION_UNSUPPORTED,
        CloseCode.ROOM_FULL,
    }
)

#: Called with every message as received (bytes or text) and its monotonic time; a
#: ``listener`` is called with the time after a binary message changed the view.
Tap = Callable[[bytes | str, float], object]


class RoomClient:
    """One websocket connection to a room (reconnected as needed); see the module doc."""

    def __init__(
        self,
        api: Api,
        access: RoomAccess,
        avatars: Sequence[Credentials] = (),
        *,
        reconnect: bool = True,
        backoff: tuple[float, float] = (0.1, 5.0),
        give_up_after: float | None = None,
        send_interval: float = 1 / 60,
        tap: Tap | None = None,
        listener: Callable[[float], None] | None = None,
        assets: bool = True,
    ) -> None:
        """``assets=False``: do not fetch the members' manifests (a client that only
        drives, like ``mien bot``); the view's ``assets`` then stay empty under v5."""
        self.api = api
        self.access = access
        self.avatars = list(avatars)
        self.reconnect = reconnect
        self.backoff = backoff
        self.give_up_after = give_up_after
        self.send_interval = send_interval
        self.tap = tap
        self.listener = listener
        self.resolve_assets = assets
        # v5: every manifest resolved so far, URL -> {file name: URL} (a recording's
        # writer reads it: its AVATAR records keep the map)
        self.manifests: dict[str, dict[str, str]] = {}
        self.view = RoomView()
        self.wanted: dict[str, Fields] = {a.avatar_id: Fields() for a in self.avatars}
        self.outboxes = {a.avatar_id: Outbox() for a in self.avatars}
        self.connects = 0  # successful joins, the first included
        self.sent_updates = 0  # StateUpdates sent, and their bytes (websocket payloads)
        self.sent_bytes = 0
        self.last_error: ErrorMessage | None = None
        # every dropped connection's close: (code, reason), oldest first (1012 "service
        # restart" from a draining node reconnects at once, like any non-fatal close)
        self.closes: list[tuple[int, str]] = []
        # v4: each driving member's link round trip to the server, ms by slot (the Latency
        # reports merged; a slot that left is dropped; empty until one comes, and with v1-v3)
        self.latency: dict[int, int] = {}
        self._ws: ClientConnection | None = None
        self._ready = asyncio.Event()
        self._changed = asyncio.Event()  # the view changed (for waiters)
        self._dirty = asyncio.Event()  # wanted state to send
        self._closing = False
        self._tasks: list[asyncio.Task[None]] = []
        self._failure: BaseException | None = None
        self._roster_members: tuple[tuple[int, str], ...] = ()  # (slot, avatar id)

    # -- lifecycle -------------------------------------------------------------------------

    async def __aenter__(self) -> RoomClient:
        await self.start()
        return self

    async def __aexit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def start(self) -> None:
        """Join (raises JoinRefused / ConnectionFailed if the first join fails), then keep
        receiving and sending in the background."""
        await self._join()
        self._tasks = [
            asyncio.create_task(self._receive_forever(), name="mien-client-recv"),
            asyncio.create_task(self._send_forever(), name="mien-client-send"),
        ]

    async def close(self) -> None:
        self._closing = True
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        if self._ws is not None:
            with contextlib.suppress(Exception):
                await self._ws.close()
        self._ws = None

    async def wait(self) -> None:
        """Until the client ends: raises what ended it (JoinRefused, ConnectionFailed)."""
        if self._tasks:
            await asyncio.wait(self._tasks, return_when=asyncio.FIRST_COMPLETED)
        if self._failure is not None:
            raise self._failure

    @property
    def joined(self) -> bool:
        return self._ready.is_set()

    async def wait_joined(self, timeout: float = 10.0) -> None:
        async with asyncio.timeout(timeout):
            await self._ready.wait()

    async def wait_for(self, predicate: Callable[[RoomView], bool], timeout: float = 10.0) -> None:
        """Until ``predicate(view)`` holds (checked after every message)."""
        async with asyncio.timeout(timeout):
            while not predicate(self.view):
                self._changed.clear()
                await self._changed.wait()

    # -- sending ---------------------------------------------------------------------------

    def set_state(self, avatar_id: str, fields: Fields) -> None:
        """Overlay ``fields`` on the avatar's wanted state; sent soon (only what changed)."""
        self.wanted[avatar_id] = self.wanted[avatar_id].merge(fields)
        self._dirty.set()

    def slot_of(self, avatar_id: str) -> int | None:
        """The slot of a driven avatar as of the latest Roster (None before it)."""
        return self._driven_slot(avatar_id)

    async def flush(self) -> int:
        """Send what changed now; returns how many StateUpdates went out."""
        ws = self._ws
        if ws is None or not self.joined:
            return 0
        n = 0
        for avatar_id, want in self.wanted.items():
            slot = self._driven_slot(avatar_id)
            if slot is None:
                continue
            diff = self.outboxes[avatar_id].diff(want)
            if diff.is_empty():
                continue
            payload = encode(StateUpdate(slot, diff))
            try:
                await ws.send(payload)
            except ConnectionClosed:
                self.outboxes[avatar_id].reset()
                return n
            n += 1
            self.sent_updates += 1
            self.sent_bytes += len(payload)
        return n

    def _driven_slot(self, avatar_id: str) -> int | None:
        for m in self._roster_members:
            if m[1] == avatar_id and m[0] in self.view.driven:
                return m[0]
        return None

    async def _send_forever(self) -> None:
        while True:
            await self._dirty.wait()
            self._dirty.clear()
            await self.flush()
            await asyncio.sleep(self.send_interval)

    # -- receiving -------------------------------------------------------------------------

    async def _receive(self, ws: ClientConnection) -> SnapshotRequest | Pong | None:
        """Read one message and apply it (a v5 Roster once its manifests are in)."""
        raw = await ws.recv()
        msg: ControlMessage | None = None
        if isinstance(raw, str):
            msg = decode_control(raw)
            if isinstance(msg, Roster | RosterUpdate) and self.resolve_assets:
                msg = await self._resolve(msg)
        return self._handle(raw, msg)

    async def _resolve(self, msg: Roster | RosterUpdate) -> Roster | RosterUpdate:
        """``msg`` with each v5 member's assets filled in from its manifest (the ones not
        resolved before are fetched together). A manifest that cannot be had is logged
        and its member left without assets (no face to draw; the rest goes on)."""
        new = sorted({m.manifest for m in msg.members if m.manifest} - self.manifests.keys())
        if new:
            got = await asyncio.gather(*(self.api.manifest(u) for u in new), return_exceptions=True)
            for url, assets in zip(new, got, strict=True):
                if isinstance(assets, ClientError):
                    log.warning("cannot load manifest %s: %s", url, assets.message)
                elif isinstance(assets, BaseException):
                    raise assets
                else:
                    self.manifests[url] = assets
        if not any(m.manifest in self.manifests for m in msg.members):
            return msg
        members = tuple(
            replace(m, assets=tuple(sorted(self.manifests[m.manifest].items())))
            if m.manifest in self.manifests
            else m
            for m in msg.members
        )
        return replace(msg, members=members)

    def _handle(
        self, raw: bytes | str, decoded: ControlMessage | None = None
    ) -> SnapshotRequest | Pong | None:
        """Apply one message to the view (``decoded``: a text message already decoded,
        its manifests resolved); returns a message to answer with, if any."""
        if self.tap is not None:
            self.tap(raw, time.monotonic())
        if isinstance(raw, str):
            msg = decode_control(raw) if decoded is None else decoded
            if isinstance(msg, Roster):
                self.view.receive_roster(msg)
                self._roster_members = tuple((m.slot, m.avatar_id) for m in msg.members)
                seated = {m.slot for m in msg.members}
                self.latency = {s: v for s, v in self.latency.items() if s in seated}
                self._dirty.set()  # slots may have moved: send what is pending
            elif isinstance(msg, RosterUpdate) and self.view.room:
                self.view.receive_roster_update(msg)
                for slot in msg.left:
                    self.latency.pop(slot, None)
                gone = set(msg.left) | {m.slot for m in msg.members}
                self._roster_members = tuple(
                    sorted(
                        [sm for sm in self._roster_members if sm[0] not in gone]
                        + [(m.slot, m.avatar_id) for m in msg.members]
                    )
                )
            elif isinstance(msg, Latency):  # the whole report, then the slots that moved
                self.latency.update(msg.members)
            elif isinstance(msg, ErrorMessage):
                self.last_error = msg
            return None
        bin_msg = decode(raw)
        reply: SnapshotRequest | Pong | None = None
        if isinstance(bin_msg, Snapshot):
            self.view.receive_snapshot(bin_msg)
        elif isinstance(bin_msg, RoomFrame):
            if self.view.receive_frame(bin_msg) is Outcome.GAP:
                log.info(
                    "gap after (%d, %d); asking for a snapshot", self.view.epoch, self.view.seq
                )
                reply = SnapshotRequest()
        elif isinstance(bin_msg, Ping):
            reply = Pong(bin_msg.nonce)
        self._changed.set()
        if self.listener is not None:
            self.listener(time.monotonic())
        return reply

    async def _join(self) -> None:
        """Connect, Hello, and read until the Roster and a Snapshot are in."""
        token = await self.api.join_token(
            self.access.room_id,
            key=self.access.key,
            invite=self.access.invite,
            avatars=self.avatars,
        )
        # the token in the subprotocol list, not the URL (URLs land in access logs)
        protocols = [Subprotocol("mien"), Subprotocol(f"mien.token.{token}")]
        try:
            ws = await connect(
                f"{self.api.ws_url}/ws",
                subprotocols=protocols,
                open_timeout=10,
                compression=None,
                max_size=1 << 20,
            )
        except InvalidStatus as e:
            raise JoinRefused(
                e.response.status_code, e.response.body.decode(errors="replace")[:120]
            ) from None
        except (OSError, InvalidHandshake, TimeoutError) as e:
            raise ConnectionFailed(f"cannot open {self.api.ws_url}/ws: {e}") from None
        claims = tuple(Claim(a.avatar_id, a.owner_token) for a in self.avatars)
        self.view.synced = False
        self.view.room = ""  # wait for this connection's own Roster
        self._roster_members = ()
        try:
            await ws.send(encode_control(Hello(PROTOCOL_VERSION, token, claims)))
            async with asyncio.timeout(10):
                while not (self.view.synced and self.view.room):
                    reply = await self._receive(ws)
                    if reply is not None:
                        await ws.send(encode(reply))
        except ConnectionClosed as e:
            raise self._refusal(e) from None
        except ProtocolError as e:
            await ws.close(int(e.code), e.message[:120])
            raise ConnectionFailed(f"the server sent a bad message: {e.message}") from None
        except TimeoutError:
            await ws.close()
            raise ConnectionFailed("joined, but no roster and snapshot within 10 s") from None
        self._ws = ws
        for box in self.outboxes.values():
            box.reset()
        self.connects += 1
        self._ready.set()
        self._dirty.set()

    def _refusal(self, e: ConnectionClosed) -> JoinRefused:
        code = e.rcvd.code if e.rcvd is not None else 1006
        reason = e.rcvd.reason if e.rcvd is not None else "connection lost"
        if self.last_error is not None and self.last_error.code == code:
            reason = self.last_error.reason
        return JoinRefused(code, reason)

    async def _receive_forever(self) -> None:
        try:
            while True:
                ws = self._ws
                assert ws is not None
                try:
                    while True:
                        reply = await self._receive(ws)
                        if reply is not None:
                            await ws.send(encode(reply))
                except ConnectionClosed as e:
                    refusal = self._refusal(e)
                except ProtocolError as e:
                    await ws.close(int(e.code), e.message[:120])
                    refusal = JoinRefused(int(e.code), e.message)
                self.closes.append((refusal.code, refusal.reason))
                self._ready.clear()
                self.view.synced = False  # until the next connection's Snapshot
                self._ws = None
                if self._closing:
                    return
                if not self.reconnect or refusal.code in FATAL_CODES:
                    raise refusal
                log.info("disconnected (%s); reconnecting", refusal.message)
                await self._rejoin()
        except ClientError as e:
            self._failure = e
            self._changed.set()

    async def _rejoin(self) -> None:
        lo, hi = self.backoff
        delay = lo
        started = time.monotonic()
        while True:
            await asyncio.sleep(delay * random.uniform(0.5, 1.0))
            try:
                await self._join()
                return
            except JoinRefused as e:
                if e.code in FATAL_CODES:
                    raise
                last: ClientError = e
            except ClientError as e:  # server down, or its REST side not up yet
                last = e
            if self.give_up_after is not None and time.monotonic() - started > self.give_up_after:
                raise last
            delay = min(hi, delay * 2)
