"""The store's token revocations on SQLite and PostgreSQL (the ``store`` fixture of
test_store_repository): one token by jti (idempotent, scoped to its room), a room-wide
"issued before", what ``token_refusal`` answers, the cursor every node polls with, and
old rows dropped once no token they could refuse is alive."""

from __future__ import annotations

import time

from test_store_repository import store  # noqa: F401  (the fixture, both databases)

from mien_server.store import Store


async def test_revocations(store: Store) -> None:  # noqa: F811
    a, _ = await store.create_room("a", 5)
    b, _ = await store.create_room("b", 5)
    start, events = await store.revocations_since(None)
    assert events == []
    now = time.time()
    first = await store.revoke_token(a.id, "tok-1", keep_s=3600, now=now)
    again = await store.revoke_token(a.id, "tok-1", keep_s=3600, now=now + 1)
    assert again.id == first.id  # revoking twice keeps one row
    assert await store.token_refusal(a.id, "tok-1", now - 5) == "token revoked"
    # the same jti in another room is another token
    assert await store.token_refusal(b.id, "tok-1", now - 5) is None
    assert await store.token_refusal(a.id, "tok-2", now - 5) is None
    wide = await store.revoke_room_tokens(a.id, keep_s=3600, now=now + 10)
    assert wide.jti is None and wide.not_before == now + 10
    why = await store.token_refusal(a.id, "tok-2", now + 9.5)
    assert why == "token revoked (room-wide)"
    assert await store.token_refusal(a.id, "tok-3", now + 10.5) is None  # issued after
    assert await store.token_refusal(b.id, "tok-2", now + 9.5) is None
    cursor, events = await store.revocations_since(start)
    assert [(e.room_id, e.jti) for e in events] == [(a.id, "tok-1"), (a.id, None)]
    assert events[1].refuses(a.id, "x", now) and not events[1].refuses(b.id, "x", now)
    assert await store.revocations_since(cursor) == (cursor, [])
    # past their keep time, rows go (at the next revocation)
    await store.revoke_token(b.id, "late", keep_s=3600, now=now + 7200)
    assert await store.token_refusal(a.id, "tok-1", now - 5) is None
    assert (await store.counts())["token_revocations"] == 1
