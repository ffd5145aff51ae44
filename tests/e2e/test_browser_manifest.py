"""The web client speaks protocol v5 through a real server (issue 15): its Hello asks for
v5, the Roster names each member's asset manifest, the page fetches each manifest URL
once (two avatars with the same files share one) and draws every face from it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from browser_helpers import (
    Bot,
    create_room,
    errors_in,
    open_room_page,
    room_link,
    upload_bundle,
    wait_members,
)

from mien_face.bundle import make_bundle
from mien_face.synthetic import make_face
from mien_protocol.manifest import manifest_url

pytestmark = [pytest.mark.browser, pytest.mark.gl]


def test_a_v5_page_draws_faces_from_manifests_fetched_once_each(
    server: Any, browser: Any, tmp_path: Path
) -> None:
    im, pupils, nose = make_face(4)
    make_bundle(im, pupils, nose=nose, name="twin").write(tmp_path / "twin")
    im, pupils, nose = make_face(5)
    make_bundle(im, pupils, nose=nose, name="other").write(tmp_path / "other")
    # the same bundle twice: two avatars, the same files, so one manifest
    avatars = [upload_bundle(server.url, tmp_path / d) for d in ("twin", "twin", "other")]
    urls = {manifest_url(a["assets"]) for a in avatars}
    assert len(urls) == 2
    room = create_room(server.url, "manifests")
    bots = [Bot(server.url, room, a) for a in avatars]
    try:
        fetched: list[str] = []
        sent: list[str] = []
        got: list[str] = []

        def on_socket(ws: Any) -> None:
            ws.on("framesent", lambda p: sent.append(p) if isinstance(p, str) else None)
            ws.on("framereceived", lambda p: got.append(p) if isinstance(p, str) else None)

        def listen(page: Any) -> None:  # before the page loads: it may open its socket early
            page.on("request", lambda r: fetched.append("/" + r.url.split("/", 3)[3]))
            page.on("websocket", on_socket)

        page = open_room_page(browser, room_link(server.url, room), before=listen)
        page.click("#watch-only")
        members = wait_members(page, 3, timeout_s=60)
        assert {m["avatarId"] for m in members} == {a["id"] for a in avatars}
        # the listeners are on before the page loads (clean-clone runs of 286fade and
        # 21a0122 saw none of the page's frames when they were put on after it loaded)
        hellos = [json.loads(t) for t in sent if t.startswith('{"type":"hello"')]
        assert hellos and all(h["version"] == 5 for h in hellos), hellos
        roster = json.loads(next(t for t in got if t.startswith('{"type":"roster"')))
        assert roster["version"] == 5
        assert {m["avatar_id"]: m["manifest"] for m in roster["members"]} == {
            a["id"]: manifest_url(a["assets"]) for a in avatars
        }
        assert sorted(u for u in fetched if u in urls) == sorted(urls), "one fetch each"
        assert not errors_in(page), page.mien_logs
        page.context.close()
    finally:
        for b in bots:
            b.close()
