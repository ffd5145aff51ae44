"""Protocol v4's mouth over real sockets: a v4 sender's mouth reaches v4 members (frames
and a late joiner's Snapshot) and never a v3 member in the same room, whose seq chain
still advances when a frame held nothing but a mouth for it."""

from __future__ import annotations

from realtime_helpers import Client, directory, join, serve, settings, token

from mien_protocol.codec import encode
from mien_protocol.messages import DEFAULT_FIELDS, Fields, Hello, RoomFrame, StateUpdate
from mien_protocol.quant import quantise_fields
from mien_protocol.sequence import is_next


async def _updates(c: Client) -> RoomFrame:
    """The next RoomFrame with updates or the next frame after ``c``'s seq, in order."""
    while True:
        msg = await c.binary()
        if isinstance(msg, RoomFrame):
            assert is_next(c.epoch, c.seq, msg.epoch, msg.seq)
            c.epoch, c.seq = msg.epoch, msg.seq
            if msg.updates or not msg.joins:
                return msg


async def test_the_mouth_reaches_v4_members_only() -> None:
    async with serve(settings(), directory()) as srv:
        ta = token(avatars=("a0",))
        alice = await join(srv.url, ta, hello=Hello(4, ta))  # v4 (v5, the default, too)
        tok = token()
        old = await join(srv.url, tok, hello=Hello(3, tok))
        assert old.roster.version == 3 and alice.roster.version == 4
        sent = Fields(gaze=(0.5, 0.0), mouth=0.6)
        await alice.ws.send(encode(StateUpdate(0, sent)))
        got4, got3 = await _updates(alice), await _updates(old)
        assert got4.updates[0].fields == quantise_fields(sent)
        assert got3.updates[0].fields == quantise_fields(sent, 3)  # no mouth
        await alice.ws.send(encode(StateUpdate(0, Fields(mouth=1.0))))
        got4, got3 = await _updates(alice), await _updates(old)
        assert alice.state[0].mouth == 1.0
        assert got3.updates == () and old.state[0].mouth == 0.0  # its default, never sent
        late4 = await join(srv.url, token())
        late3 = await join(srv.url, (t3 := token()), hello=Hello(3, t3))
        (e4,) = late4.snapshot.entries
        (e3,) = late3.snapshot.entries
        assert e4.fields == DEFAULT_FIELDS.merge(
            quantise_fields(Fields(gaze=(0.5, 0.0), mouth=1.0))
        )
        assert e3.fields.mouth is None and e3.fields.gaze == e4.fields.gaze
        for c in (alice, old, late4, late3):
            await c.ws.close()
