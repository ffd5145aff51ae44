"""What a person sees when something is wrong, asserted word for word: a bad link, an
expired invite or join token, an unknown room, a full room, and a lost server — which the
page survives: it says so, reconnects with backoff when the server is back, says
"Reconnected." and resends its face's state, so the other page sees it again."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
from browser_helpers import (
    SECRET,
    create_room,
    errors_in,
    open_room_page,
    room_link,
    upload_bundle,
    wait_members,
)

from mien_face.bundle import make_bundle
from mien_face.synthetic import make_face
from mien_server import auth

pytestmark = [pytest.mark.browser, pytest.mark.slow]

BAD_LINK = "This room link is not valid. Ask the person who invited you for a new link."
EXPIRED = "This room link has expired. Ask the person who invited you for a new link."
UNKNOWN_ROOM = "This room does not exist. Check the link."
ROOM_FULL = "This room is full. Try again later."
LOST = "Connection lost. Reconnecting…"
RECONNECTED = "Reconnected."


@pytest.fixture(scope="module")
def faces(server: Any, tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    root = tmp_path_factory.mktemp("bundles")
    out = []
    for seed in (6, 7):
        im, pupils, nose = make_face(seed)
        make_bundle(im, pupils, nose=nose, name=f"synthetic-{seed}").write(root / str(seed))
        out.append(upload_bundle(server.url, root / str(seed)))
    return out


def message_is(page: Any, text: str, timeout_s: float = 15.0) -> None:
    """Wait until the page shows ``text`` in its message bar. Text and visibility are
    checked in one step: a transient message ("Reconnected.") may hide itself right after."""
    page.wait_for_function(
        "(t) => { const el = document.getElementById('message');"
        " return el.textContent === t && !el.hidden && el.offsetParent !== null; }",
        arg=text,
        timeout=timeout_s * 1000,
    )


def test_bad_invite(server: Any, browser: Any) -> None:
    room = create_room(server.url, "bad invite")
    page = open_room_page(browser, f"{server.url}/#room={room['id']}&invite=not-a-token")
    message_is(page, BAD_LINK)
    forged = room["invite_token"][:-4] + (
        "AAAA" if not room["invite_token"].endswith("AAAA") else "BBBB"
    )
    page.goto(f"{server.url}/#room={room['id']}&invite={forged}")
    page.reload()
    message_is(page, BAD_LINK)
    page.context.close()


def test_link_without_credential(server: Any, browser: Any) -> None:
    page = open_room_page(browser, f"{server.url}/#room=somewhere")
    message_is(page, BAD_LINK)
    assert page.locator("#create-room").is_visible(), "the start screen is offered"
    page.context.close()


def test_forged_join_token(server: Any, browser: Any) -> None:
    room = create_room(server.url, "forged")
    token = auth.sign("some other secret", "join", room["id"], ttl_s=600)
    page = open_room_page(browser, f"{server.url}/#room={room['id']}&token={token}")
    message_is(page, BAD_LINK)
    page.context.close()


def test_expired_invite(server: Any, browser: Any) -> None:
    room = create_room(server.url, "expired invite")
    invite = auth.sign(SECRET, "invite", room["id"], ttl_s=-60)
    page = open_room_page(browser, f"{server.url}/#room={room['id']}&invite={invite}")
    message_is(page, EXPIRED)
    page.context.close()


def test_expired_join_token(server: Any, browser: Any) -> None:
    room = create_room(server.url, "expired token")
    token = auth.sign(SECRET, "join", room["id"], ttl_s=-60)
    page = open_room_page(browser, f"{server.url}/#room={room['id']}&token={token}")
    message_is(page, EXPIRED)
    page.context.close()


def test_unknown_room(server: Any, browser: Any) -> None:
    room = create_room(server.url, "real")
    page = open_room_page(browser, f"{server.url}/#room=no-such-room&invite={room['invite_token']}")
    message_is(page, UNKNOWN_ROOM)
    page.context.close()


def test_full_room(server: Any, browser: Any, faces: list[dict[str, Any]]) -> None:
    room = create_room(server.url, "tiny", max_members=1)
    link = room_link(server.url, room)
    first = open_room_page(browser, link, faces[0])
    wait_members(first, 1)
    second = open_room_page(browser, link, faces[1])
    message_is(second, ROOM_FULL)
    assert first.inner_text("#message") == "", "the member already in is not disturbed"
    assert not errors_in(first)
    first.context.close()
    second.context.close()


def test_lost_server_reconnects_and_resyncs(
    server: Any, browser: Any, faces: list[dict[str, Any]]
) -> None:
    link = room_link(server.url, create_room(server.url, "restart"))
    a = open_room_page(browser, link, faces[0])
    b = open_room_page(browser, link, faces[1])
    wait_members(a, 2)
    wait_members(b, 2)
    a.click("[data-expression=surprise]")
    a_id = faces[0]["id"]

    def b_sees_surprise() -> bool:
        return any(
            m["avatarId"] == a_id and [int(i) for i, _ in m["fields"]["expressions"]] == [2]
            for m in b.evaluate("mienTest.members()")
        )

    deadline = time.monotonic() + 5
    while not b_sees_surprise():
        assert time.monotonic() < deadline, "B never saw A's surprise"
        time.sleep(0.05)
    snapshots = b.evaluate("mienTest.view().state.snapshots")
    server.stop()
    message_is(a, LOST)
    message_is(b, LOST)
    time.sleep(2.0)  # down for a while: several reconnect attempts fail
    assert a.inner_text("#message") == LOST
    server.start()
    began = time.monotonic()
    message_is(a, RECONNECTED, timeout_s=30)
    # B may have reconnected first, and "Reconnected." hides itself after a few seconds.
    b.wait_for_function(
        f"mienTest.messages.slice(-3).includes({json.dumps(RECONNECTED)})", timeout=30_000
    )
    print(f"\nreconnected {time.monotonic() - began:.1f} s after the server answered again")
    wait_members(a, 2)
    wait_members(b, 2)
    # What B knows now comes from the restarted server, not from before the outage.
    b.wait_for_function(f"mienTest.view().state.snapshots > {snapshots}", timeout=10_000)
    deadline = time.monotonic() + 10
    while not b_sees_surprise():
        assert time.monotonic() < deadline, "after the restart B never saw A's surprise again"
        time.sleep(0.05)
    # While the server was down the page's requests were refused; nothing else went wrong.
    unexpected = [e for e in errors_in(a) + errors_in(b) if "ERR_CONNECTION_REFUSED" not in e]
    assert not unexpected, unexpected
    a.context.close()
    b.context.close()


def test_ci_has_the_browser() -> None:
    """In CI the browser tests must not be skipped for want of Chromium or Playwright."""
    if __import__("os").environ.get("CI", "").lower() != "true":
        pytest.skip("only meaningful with CI=true")
    assert Path("/usr/bin/chromium").exists()
    __import__("playwright.sync_api")
