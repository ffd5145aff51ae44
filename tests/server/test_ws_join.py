"""End-to-end: real uvicorn on 127.0.0.1, real websockets clients. Join (Roster and
Snapshot), presence, one frame per tick, ownership, handshake refusals, resync."""

from __future__ import annotations

import asyncio

import pytest
from realtime_helpers import directory, join, serve, settings, token
from websockets.exceptions import ConnectionClosed, InvalidStatus

from mien_protocol.codec import decode_control, encode, encode_control
from mien_protocol.errors import CloseCode
from mien_protocol.manifest import manifest_url
from mien_protocol.messages import (
    Fields,
    Hello,
    Join,
    RoomFrame,
    RosterUpdate,
    Snapshot,
    SnapshotRequest,
    StateUpdate,
)
from mien_protocol.sequence import is_next
from mien_server.directory import RoomInfo

GAZE = Fields(gaze=(0.5, -0.25))


async def closed_with(ws: object, timeout: float = 3.0) -> tuple[int, str]:
    from websockets.asyncio.client import ClientConnection

    assert isinstance(ws, ClientConnection)
    with pytest.raises(ConnectionClosed):
        while True:
            await asyncio.wait_for(ws.recv(), timeout)
    assert ws.close_code is not None
    return ws.close_code, ws.close_reason or ""


async def test_join_gets_roster_and_snapshot_without_deflate() -> None:
    d = directory()
    async with serve(settings(), d) as srv:
        # the client offers permessage-deflate (websockets' default); the server declines
        alice = await join(srv.url, token(avatars=("a0",)))
        assert alice.ws.response is not None
        assert alice.ws.response.headers.get("Sec-WebSocket-Extensions") is None
        assert alice.ws.protocol.extensions == []
        r = alice.roster
        assert r.room == "r0" and r.expression_library == "sha256-lib1"
        assert [(m.slot, m.avatar_id) for m in r.members] == [(0, "a0")]
        # v5 (the default): the member names its assets' manifest, which the node stored
        # before the Roster went out (v1-v4 carry the assets: test_ws_manifest.py)
        assert r.members[0].manifest == manifest_url(d.avatars["a0"].assets)
        assert d.manifests[r.members[0].manifest] == d.avatars["a0"].assets
        assert r.driven == (0,)
        # a's own join travels in the next frame; its Snapshot predates it
        assert alice.snapshot.members == ()
        frame = await alice.binary()
        assert isinstance(frame, RoomFrame) and frame.joins == (Join(0, "a0"),)
        assert is_next(alice.epoch, alice.seq, frame.epoch, frame.seq)

        await alice.ws.send(encode(StateUpdate(0, GAZE)))
        frame = await alice.binary()
        assert [(e.slot, e.fields.gaze) for e in frame.updates] == [(0, (64 / 127, -32 / 127))]

        # a later joiner sees a0 and its current state in the Snapshot, and its roster
        bob = await join(srv.url, token(avatars=("a1",)))
        assert [m.avatar_id for m in bob.roster.members] == ["a0", "a1"]
        assert bob.roster.driven == (1,)
        assert bob.snapshot.members == (Join(0, "a0"),)
        (entry,) = bob.snapshot.entries
        assert (
            entry.slot == 0
            and entry.fields.is_full()
            and entry.fields.gaze == (64 / 127, -32 / 127)
        )
        # everyone (alice too) gets what changed in the roster (v3: a roster_update with
        # just b), then the frame with b's join
        update = decode_control(await asyncio.wait_for(alice.ws.recv(), 2))
        assert isinstance(update, RosterUpdate)
        assert [m.avatar_id for m in update.members] == ["a1"] and update.left == ()
        frame = await alice.binary()
        assert frame.joins == (Join(1, "a1"),)
        await bob.ws.close()
        frame = await alice.binary()
        assert frame.leaves == (1,) and frame.joins == ()
        await alice.ws.close()


async def test_two_senders_in_one_tick_share_one_frame() -> None:
    async with serve(settings(tick_hz=5.0), directory()) as srv:
        viewer = await join(srv.url, token())
        a = await join(srv.url, token(avatars=("a0",)))
        b = await join(srv.url, token(avatars=("a1",)))
        # drain the presence frames and rosters
        await asyncio.sleep(0.5)
        while True:
            try:
                await asyncio.wait_for(viewer.ws.recv(), 0.05)
            except TimeoutError:
                break
        await a.ws.send(encode(StateUpdate(0, Fields(eyes=(1.0, 1.0)))))
        first = await viewer.binary()  # a lone update goes out at once
        await a.ws.send(encode(StateUpdate(0, Fields(head=(10.0, 0.0, 0.0)))))
        await b.ws.send(encode(StateUpdate(1, GAZE)))
        await a.ws.send(encode(StateUpdate(0, Fields(head=(20.0, 5.0, 0.0)))))
        both = await viewer.binary()
        assert [e.slot for e in first.updates] == [0]
        assert is_next(first.epoch, first.seq, both.epoch, both.seq)
        assert [e.slot for e in both.updates] == [0, 1]
        # latest wins per field: a's two head updates coalesced into one entry
        assert both.updates[0].fields == Fields(head=(20.0, 5.0, 0.0))
        assert both.updates[1].fields.gaze is not None
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(viewer.ws.recv(), 0.3)
        for c in (viewer, a, b):
            await c.ws.close()


async def test_driving_another_slot_closes_1008_and_delivers_nothing() -> None:
    async with serve(settings(), directory()) as srv:
        viewer = await join(srv.url, token())
        a = await join(srv.url, token(avatars=("a0",)))
        b = await join(srv.url, token(avatars=("a1",)))
        await asyncio.sleep(0.2)
        await b.ws.send(encode(StateUpdate(0, GAZE)))  # slot 0 is a's
        code, reason = await closed_with(b.ws)
        assert code == CloseCode.POLICY_VIOLATION and "not driven" in reason
        frames = []
        with pytest.raises(TimeoutError):
            while True:
                frames.append(await viewer.binary(timeout=0.4))
        assert all(not f.updates for f in frames if isinstance(f, RoomFrame))
        await a.ws.close()
        await viewer.ws.close()


async def test_bad_and_expired_tokens_are_refused_with_codes() -> None:
    async with serve(settings(), directory()) as srv:
        from websockets.asyncio.client import connect

        cases = [
            ("garbage", CloseCode.BAD_TOKEN),
            (token() + "x", CloseCode.BAD_TOKEN),
            (token(ttl_s=-5), CloseCode.TOKEN_EXPIRED),
            (token(room="nope"), CloseCode.UNKNOWN_ROOM),
            (token(avatars=("zz",)), CloseCode.UNKNOWN_AVATAR),
        ]
        for tok, want in cases:
            ws = await connect(f"{srv.url}/ws?token={tok}")
            err = decode_control(await asyncio.wait_for(ws.recv(), 2))
            assert err.code == want  # type: ignore[union-attr]
            code, _ = await closed_with(ws)
            assert code == want
        # a hello with another protocol version
        ws = await connect(f"{srv.url}/ws?token={token()}")
        await ws.send(encode_control(Hello(99, token())))
        code, _ = await closed_with(ws)
        assert code == CloseCode.VERSION_UNSUPPORTED


async def test_origin_allow_list() -> None:
    s = settings(allowed_origins=["https://app.example"])
    async with serve(s, directory()) as srv:
        with pytest.raises(InvalidStatus) as info:
            await join(srv.url, token(), origin="https://evil.example")
        assert info.value.response.status_code == 403
        for origin in (srv.http, "https://app.example", None):
            c = await join(srv.url, token(), origin=origin)
            await c.ws.close()


async def test_frame_over_the_cap_closes_1009() -> None:
    async with serve(settings(), directory()) as srv:
        a = await join(srv.url, token(avatars=("a0",)), max_size=None)
        await a.ws.send(b"\x02" + bytes(64 * 1024))
        code, _ = await closed_with(a.ws)
        assert code == CloseCode.MESSAGE_TOO_BIG


async def test_gap_then_snapshot_request_resyncs() -> None:
    async with serve(settings(), directory()) as srv:
        viewer = await join(srv.url, token())
        a = await join(srv.url, token(avatars=("a0",)))
        for i in range(3):
            await a.ws.send(encode(StateUpdate(0, Fields(wrinkle=i / 4))))
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.1)
        # the viewer "missed" everything so far: it asks for a Snapshot. One the server
        # sent before may come first: on a loaded machine the viewer can be late with
        # the read probe, be skipped, and resume from a Snapshot made then, before a0's
        # seat was in a frame (a clean-clone run of 68e10a3 read one with no members)
        await viewer.ws.send(encode(SnapshotRequest()))
        while True:
            msg = await viewer.binary()
            if isinstance(msg, Snapshot) and msg.members:
                break
        assert msg.members == (Join(0, "a0"),)
        assert msg.entries[0].fields.wrinkle == 128 / 255
        await a.ws.send(encode(StateUpdate(0, GAZE)))
        frame = await viewer.binary()
        assert is_next(msg.epoch, msg.seq, frame.epoch, frame.seq)
        await a.ws.close()
        await viewer.ws.close()


async def test_epoch_changes_after_restart() -> None:
    d = directory()
    epochs = []
    for _ in range(2):
        async with serve(settings(), d) as srv:
            c = await join(srv.url, token())
            epochs.append(c.snapshot.epoch)
            await c.ws.close()
        await asyncio.sleep(0.15)
    assert epochs[0] != epochs[1] and all(1 <= e <= 127 for e in epochs)


async def test_connection_limits_per_address_room_and_node() -> None:
    from websockets.asyncio.client import connect

    async def refused(tok: str) -> int:
        ws = await connect(f"{srv.url}/ws?token={tok}")
        code, _ = await closed_with(ws)
        return code

    d = directory(max_members=2)
    async with serve(settings(max_connections_per_client=3), d) as srv:
        cs = [await join(srv.url, token()) for _ in range(2)]
        assert await refused(token()) == CloseCode.ROOM_FULL
        d.rooms["r1"] = RoomInfo("r1", "x", 10, "")
        cs.append(await join(srv.url, token(room="r1")))
        # 3 connections from 127.0.0.1 (2 in r0, 1 in r1): the address limit
        assert await refused(token(room="r1")) == CloseCode.TRY_AGAIN_LATER
        for c in cs:
            await c.ws.close()
    async with serve(settings(max_connections=1), d) as srv:
        c = await join(srv.url, token())
        assert await refused(token()) == CloseCode.TRY_AGAIN_LATER
        await c.ws.close()


async def test_handshake_timeout() -> None:
    from websockets.asyncio.client import connect

    d = directory()
    async with serve(settings(handshake_timeout_s=0.3), d) as srv:
        ws = await connect(f"{srv.url}/ws?token={token()}")  # never sends its hello
        code, reason = await closed_with(ws)
        # 1013: worth a retry (the directory may be the slow one, as below)
        assert code == CloseCode.TRY_AGAIN_LATER and "handshake" in reason
        d.delay_s = 0.5  # a directory slower than the timeout
        ws = await connect(f"{srv.url}/ws?token={token()}")
        code, _ = await closed_with(ws)
        assert code == CloseCode.TRY_AGAIN_LATER


async def test_metrics_text() -> None:
    async with serve(settings(), directory()) as srv:
        a = await join(srv.url, token(avatars=("a0",)))
        for i in range(5):
            await a.ws.send(encode(StateUpdate(0, Fields(gaze=(i / 10, 0.0)))))
        await asyncio.sleep(0.2)
        assert srv.rt is not None
        text = srv.rt.metrics_text().decode()
        for name in (
            'mien_ws_received_bytes_total{room="r0"}',
            'mien_ws_sent_bytes_total{room="r0"}',
            "mien_frame_bytes_per_avatar_count",
            "mien_tick_seconds_bucket",
            'mien_room_members{room="r0"} 1.0',
            "mien_coalesced_updates_total",
            "mien_flush_delay_seconds_count",
            "mien_state_update_bytes_sum",
        ):
            assert name in text, name
        await a.ws.close()


async def test_works_on_uvicorns_stock_protocol_too() -> None:
    # without mien's protocol class there is no transport to ask: writes go through tasks
    async with serve(settings(), directory(), stock=True) as srv:
        viewer = await join(srv.url, token())
        a = await join(srv.url, token(avatars=("a0",)))
        await asyncio.sleep(0.1)
        await a.ws.send(encode(StateUpdate(0, GAZE)))
        while True:
            frame = await viewer.binary()
            if frame.updates:
                break
        assert frame.updates[0].slot == 0
        await a.ws.close()
        await viewer.ws.close()
