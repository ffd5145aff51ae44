"""The room's side of protocol v5 (no I/O): each seat carries its assets' manifest URL;
v5 members get Rosters and RosterUpdates naming it, v3/v4 members the assets inline, each
form encoded once per publication; and a changed avatar is published even in a room
where nothing else happens (no one drives: no frame would carry it otherwise)."""

from __future__ import annotations

import json

from mien_protocol.codec import decode_control
from mien_protocol.manifest import manifest_url
from mien_protocol.messages import Roster, RosterUpdate
from mien_server.room import Room

OLD = (("texture.png", "/assets/" + "1" * 64), ("uvset.json", "/assets/" + "2" * 64))
NEW = (("texture.png", "/assets/" + "1" * 64), ("uvset.json", "/assets/" + "3" * 64))


def test_seats_carry_their_manifest_and_each_version_gets_its_form() -> None:
    room = Room("r", 1, presence_interval=0.0)
    room.join("v5", [("a", OLD)], version=5)
    room.join("v4", [("b", OLD)], version=4)
    room.join("v2", [], version=2)
    assert room.seats[0].manifest == manifest_url(OLD)
    f = room.flush(now=1.0)
    rosters = {k: decode_control(str(room.deliver(k, f, True)[0])) for k in ("v5", "v4", "v2")}
    for k, r in rosters.items():
        assert isinstance(r, Roster) and r.version == int(k[1])
    assert [(m.avatar_id, m.manifest, m.assets) for m in rosters["v5"].members] == [
        ("a", manifest_url(OLD), ()),
        ("b", manifest_url(OLD), ()),
    ]
    for k in ("v4", "v2"):
        assert [(m.avatar_id, m.assets) for m in rosters[k].members] == [("a", OLD), ("b", OLD)]
    # a change: the v5 member's update names the new manifest, the v4 one's the new assets
    assert room.reassets("a", NEW)
    f = room.flush(now=2.0)
    (u5,) = room.deliver("v5", f, True)
    (u4,) = room.deliver("v4", f, True)
    (whole,) = room.deliver("v2", f, True)
    m5, m4 = decode_control(str(u5)), decode_control(str(u4))
    assert isinstance(m5, RosterUpdate) and m5.version == 5
    assert [(m.slot, m.manifest) for m in m5.members] == [(0, manifest_url(NEW))]
    assert isinstance(m4, RosterUpdate) and m4.version == 3
    assert [(m.slot, m.assets) for m in m4.members] == [(0, NEW)]
    assert '"manifest"' not in str(u4) and '"assets"' not in str(u5)
    assert json.loads(str(whole))["type"] == "roster"


def test_only_the_forms_someone_takes_are_encoded() -> None:
    room = Room("r", 1, presence_interval=0.0)
    room.join("v5", [("a", OLD)], version=5)
    room.flush(now=1.0)
    room.deliver("v5", None, True)
    room.reassets("a", NEW)
    room.flush(now=2.0)
    assert room._update is not None and room._update[1] == "" and room._update[2]
    room.leave("v5")
    room.join("v3", [("c", OLD)], version=3)
    room.flush(now=3.0)
    assert room._update is not None and room._update[1] and room._update[2] == ""


def test_a_changed_avatar_in_an_idle_room_still_goes_out() -> None:
    room = Room("r", 1, presence_interval=0.25)
    room.join("v5", [("a", OLD)], version=5)
    room.join("viewer", [], version=5)
    f = room.flush(now=10.0)
    for k in ("v5", "viewer"):
        room.deliver(k, f, True)
    assert not room.has_work()
    assert room.reassets("a", NEW)
    # within the presence interval nothing is published yet, but the room has work, so
    # its frame task comes back for it (before the fix it went idle and the change
    # waited for the next join, leave or state change)
    assert room.flush(now=10.1) is None
    assert room.has_work()
    f = room.flush(now=10.3)
    (update,) = room.deliver("viewer", f, True)
    msg = decode_control(str(update))
    assert isinstance(msg, RosterUpdate)
    assert [m.manifest for m in msg.members] == [manifest_url(NEW)]
    assert not room.has_work()
