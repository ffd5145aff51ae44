"""Protocol v5 on a real server (issue 15): a Roster member names its avatar's asset
manifest, which serves from /assets like the images (the asset map, each URL of which
serves too), while v4 members of the same room keep getting the map inline; the entry is
~130 bytes, not ~1 kB; a changed image gives a new manifest URL in the RosterUpdate and
the old one keeps serving; an avatar stored without one gets it when it joins."""

from __future__ import annotations

import asyncio
import hashlib
import io
import json
import sqlite3
from typing import TYPE_CHECKING, Any

import httpx
import pytest
from PIL import Image, ImageOps
from realtime_helpers import Client, join, rest_join_token
from test_rest_avatars import bundle_files
from websockets.asyncio.client import connect

from mien_protocol.codec import decode_control, encode_control
from mien_protocol.manifest import manifest_url
from mien_protocol.messages import Hello, Member, Roster, RosterUpdate

if TYPE_CHECKING:
    from conftest import LiveServer


def _avatar(c: httpx.Client, bundle: dict[str, bytes], name: str) -> dict[str, Any]:
    r = c.post("/api/avatars/bundle", files=bundle_files(bundle), data={"name": name})
    assert r.status_code == 201, r.text
    return dict(r.json())


def _served_manifest(c: httpx.Client, url: str) -> dict[str, str]:
    """GET a manifest as a client does: immutable JSON whose bytes hash to its URL."""
    r = c.get(url)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/json"
    assert r.headers["cache-control"] == "public, max-age=31536000, immutable"
    assert url == "/assets/" + hashlib.sha256(r.content).hexdigest()
    assert r.headers["etag"] == f'"{url.rsplit("/", 1)[1]}"'
    assets: dict[str, str] = r.json()
    return assets


async def _roster_update(
    client: Client, timeout: float = 5.0, naming: str | None = None
) -> RosterUpdate:
    """The next RosterUpdate with members (``naming``: the next that names that avatar;
    presence is paced, so one update may also name a join announced late, the member's
    own included)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        raw = await asyncio.wait_for(client.ws.recv(), max(0.01, deadline - loop.time()))
        if isinstance(raw, str):
            msg = decode_control(raw)
            if not isinstance(msg, RosterUpdate) or not msg.members:
                continue
            if naming is None or any(m.avatar_id == naming for m in msg.members):
                return msg


def test_v5_members_get_manifests_that_serve_and_v4_members_the_assets_inline(
    live_server: LiveServer, astronaut_bundle: dict[str, bytes]
) -> None:
    with live_server.client() as c:
        ann, ben = (_avatar(c, astronaut_bundle, n) for n in ("ann", "ben"))
        room = c.post("/api/rooms", json={"name": "manifests"}).json()
        tok_ann, tok_ben, tok_viewer = (
            rest_join_token(c, room, ann),
            rest_join_token(c, room, ben),
            rest_join_token(c, room),
        )
    want = {ann["id"]: ann["assets"], ben["id"]: ben["assets"]}

    async def scenario() -> tuple[Roster, Roster, RosterUpdate]:
        v5 = await join(live_server.ws_url, tok_ann)  # the default version
        v4 = await join(live_server.ws_url, tok_ben, hello=Hello(4, tok_ben))
        update = await _roster_update(v5, naming=ben["id"])  # ben joined
        viewer = await join(live_server.ws_url, tok_viewer)
        for cl in (v5, v4, viewer):
            await cl.ws.close()
        assert v5.roster.version == 5 and v4.roster.version == 4
        return viewer.roster, v4.roster, update

    viewer, old, update = asyncio.run(scenario())
    # the v4 member: every member's assets inline, as before v5
    assert {m.avatar_id: dict(m.assets) for m in old.members} == want
    assert all(m.manifest == "" for m in old.members)
    # the v5 members: a manifest URL each (in the Roster and the RosterUpdate), no assets
    assert all(m.assets == () and m.manifest for m in update.members), update
    assert update.version == 5
    by_id = {m.avatar_id: m.manifest for m in viewer.members}
    (ben_entry,) = (m for m in update.members if m.avatar_id == ben["id"])
    assert by_id[ben["id"]] == ben_entry.manifest
    with live_server.client() as c:
        for avatar_id, url in by_id.items():
            assert url == manifest_url(want[avatar_id])
            assets = _served_manifest(c, url)
            assert assets == want[avatar_id]  # what v4 gets inline, what REST says
            for name, asset in assets.items():
                r = c.get(asset)
                assert r.status_code == 200, name
                assert asset.endswith(hashlib.sha256(r.content).hexdigest())


def test_a_v5_roster_entry_is_a_tenth_of_a_v4_one(
    live_server: LiveServer, astronaut_bundle: dict[str, bytes]
) -> None:
    n = 24
    with live_server.client() as c:
        avatars = [_avatar(c, astronaut_bundle, f"big{i}") for i in range(n)]
        room = c.post("/api/rooms", json={"name": "size"}).json()
        driver = rest_join_token(c, room, *avatars)  # one connection drives them all
        viewer = rest_join_token(c, room)

    async def scenario() -> tuple[str, str]:
        d = await join(live_server.ws_url, driver)
        assert len(d.roster.members) == n
        v5 = await _raw_roster(live_server.ws_url, viewer, 5)
        v4 = await _raw_roster(live_server.ws_url, viewer, 4)
        await d.ws.close()
        return v5, v4

    v5, v4 = asyncio.run(scenario())
    per5, per4 = len(v5.encode()) / n, len(v4.encode()) / n
    print(f"a Roster of {n} members: v5 {per5:.0f} B a member, v4 {per4:.0f} B")
    assert len(json.loads(v5)["members"]) == len(json.loads(v4)["members"]) == n
    assert per5 < 160
    assert per4 > 800  # ten-odd asset URLs of 80 bytes each


async def _raw_roster(url: str, tok: str, version: int) -> str:
    """The first Roster's text a connection of ``version`` gets."""
    async with connect(f"{url}/ws?token={tok}", open_timeout=5) as ws:
        await ws.send(encode_control(Hello(version, tok)))
        while True:
            raw = await asyncio.wait_for(ws.recv(), 5)
            if isinstance(raw, str) and raw.startswith('{"type":"roster"'):
                return raw


def _inverted(c: httpx.Client, url: str) -> bytes:
    img = ImageOps.invert(Image.open(io.BytesIO(c.get(url).content)).convert("RGB"))
    buf = io.BytesIO()
    img.save(buf, "PNG")
    return buf.getvalue()


def test_changed_images_get_a_new_manifest_and_the_old_one_still_serves(
    live_server: LiveServer, astronaut_bundle: dict[str, bytes]
) -> None:
    with live_server.client() as c:
        eve = _avatar(c, astronaut_bundle, "eve")
        room = c.post("/api/rooms", json={"name": "edits"}).json()
        tok_eve, tok_viewer = rest_join_token(c, room, eve), rest_join_token(c, room)
        closed = _inverted(c, eve["assets"]["closed.png"])
    auth = {"Authorization": f"Bearer {eve['owner_token']}"}

    async def scenario() -> tuple[str, Member, dict[str, str]]:
        driver = await join(live_server.ws_url, tok_eve)
        viewer = await join(live_server.ws_url, tok_viewer)
        (before,) = viewer.roster.members
        async with httpx.AsyncClient(base_url=live_server.url) as c:
            r = await c.put(
                f"/api/avatars/{eve['id']}/images/closed",
                files={"file": ("closed.png", closed, "image/png")},
                headers=auth,
            )
            assert r.status_code == 200, r.text
        # (a join announced late by the paced presence may come first: the edit's is
        # the update that names eve with another manifest)
        while True:
            update = await _roster_update(viewer, naming=eve["id"])
            (m,) = (m for m in update.members if m.avatar_id == eve["id"])
            if m.manifest != before.manifest:
                break
        for cl in (driver, viewer):
            await cl.ws.close()
        return before.manifest, m, dict(r.json()["assets"])

    old_url, m, now = asyncio.run(scenario())
    assert m.avatar_id == eve["id"] and m.manifest != old_url
    assert m.manifest == manifest_url(now)
    assert now["closed.png"] != eve["assets"]["closed.png"]
    with live_server.client() as c:
        assert _served_manifest(c, m.manifest) == now
        assert _served_manifest(c, old_url) == eve["assets"]  # content-addressed: kept
        # deleting the avatar takes its manifests with it
        assert c.delete(f"/api/avatars/{eve['id']}", headers=auth).status_code == 204
        for url in (m.manifest, old_url):
            assert c.get(url).status_code == 404


def test_an_avatar_stored_without_a_manifest_gets_one_when_it_joins(
    live_server: LiveServer, astronaut_bundle: dict[str, bytes]
) -> None:
    with live_server.client() as c:
        old = _avatar(c, astronaut_bundle, "stored-before-v5")
        room = c.post("/api/rooms", json={"name": "upgrade"}).json()
        tok = rest_join_token(c, room, old)
        url = manifest_url(old["assets"])
        assert c.get(url).status_code == 200
        # as a server before v5 left it: the avatar and its files, no manifest
        con = sqlite3.connect(live_server.db)
        with con:
            con.execute("DELETE FROM manifests WHERE avatar_id = ?", (old["id"],))
        con.close()
        assert c.get(url).status_code == 404

    async def scenario() -> str:
        cl = await join(live_server.ws_url, tok)
        await cl.ws.close()
        return cl.roster.members[0].manifest

    assert asyncio.run(scenario()) == url
    with live_server.client() as c:
        assert _served_manifest(c, url) == old["assets"]


@pytest.mark.parametrize("version", [1, 2, 3])
def test_older_versions_get_their_rosters_as_before(
    live_server: LiveServer, astronaut_bundle: dict[str, bytes], version: int
) -> None:
    with live_server.client() as c:
        a = _avatar(c, astronaut_bundle, f"v{version}")
        room = c.post("/api/rooms", json={"name": f"v{version}"}).json()
        tok = rest_join_token(c, room, a)

    async def scenario() -> Roster:
        cl = await join(live_server.ws_url, tok, hello=Hello(version, tok))
        await cl.ws.close()
        return cl.roster

    roster = asyncio.run(scenario())
    assert roster.version == version
    assert [(m.avatar_id, dict(m.assets), m.manifest) for m in roster.members] == [
        (a["id"], a["assets"], "")
    ]
