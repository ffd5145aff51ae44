"""The store on its own, on SQLite and on PostgreSQL (127.0.0.1:5432, database ``test``,
a schema of its own per test): migrations to head (twice is a no-op), content-addressed
blobs shared between avatars and dropped with their last link, file replacement in one
transaction, rooms and the server-wide expression library."""

from __future__ import annotations

import os
import secrets
from collections.abc import AsyncIterator
from pathlib import Path

import pytest

from mien_face.errors import ExpressionError
from mien_server.errors import Conflict
from mien_server.store import Store

PG_URL = "postgresql+asyncpg://postgres@127.0.0.1:5432/test"
FILES = {"texture.png": b"tex", "closed.png": b"closed", "uvset.json": b"{}"}


async def _pg_store() -> tuple[Store, str] | None:
    try:
        import asyncpg
    except ImportError:
        return None
    schema = f"mien_test_{secrets.token_hex(4)}"
    try:
        con = await asyncpg.connect(
            host="127.0.0.1", port=5432, database="test", user="postgres", timeout=3
        )
    except (OSError, asyncpg.PostgresError):
        return None
    await con.execute(f"CREATE SCHEMA {schema}")
    await con.close()
    return Store(PG_URL, connect_args={"server_settings": {"search_path": schema}}), schema


async def _drop_schema(schema: str) -> None:
    import asyncpg

    con = await asyncpg.connect(host="127.0.0.1", port=5432, database="test", user="postgres")
    await con.execute(f"DROP SCHEMA {schema} CASCADE")
    await con.close()


@pytest.fixture(params=["sqlite", "postgresql"])
async def store(request: pytest.FixtureRequest, tmp_path: Path) -> AsyncIterator[Store]:
    schema = None
    if request.param == "sqlite":
        st = Store(f"sqlite+aiosqlite:///{tmp_path / 'mien.db'}")
    else:
        made = await _pg_store()
        if made is None:
            if os.environ.get("CI") == "true":
                pytest.fail("PostgreSQL at 127.0.0.1:5432 (database test) is not reachable")
            pytest.skip("PostgreSQL at 127.0.0.1:5432 is not reachable (or asyncpg missing)")
        st, schema = made
    await st.open()
    try:
        yield st
    finally:
        await st.close()
        if schema is not None:
            await _drop_schema(schema)


async def make(
    store: Store, name: str = "a", files: dict[str, bytes] | None = None
) -> tuple[str, str]:
    rec, token = await store.create_avatar(
        name, files or FILES, uvset={"u": 1}, meta={"format": "mien-avatar"}, texture_size=(4, 5)
    )
    return rec.id, token


async def test_migrations_are_idempotent(store: Store) -> None:
    await store.close()
    await store.open()
    await store.ping()
    assert (await store.counts())["avatars"] == 0


async def test_avatar_round_trip_and_owner(store: Store) -> None:
    avatar_id, token = await make(store, "Ada")
    rec = await store.get_avatar(avatar_id)
    assert rec is not None and rec.name == "Ada" and rec.texture_size == (4, 5)
    assert set(rec.files) == {*FILES, "avatar.json"}
    assert rec.created.tzinfo is not None
    assert await store.owner_matches(avatar_id, token) is True
    assert await store.owner_matches(avatar_id, "nope") is False
    assert await store.owner_matches("ghost", token) is None
    info = await store.avatar(avatar_id)
    assert info is not None and info.assets["texture.png"].startswith("/assets/")
    blob = await store.blob(rec.files["texture.png"])
    assert blob is not None and blob.data == b"tex" and blob.media_type == "image/png"


async def test_blobs_are_shared_and_dropped_with_their_last_link(store: Store) -> None:
    a, _ = await make(store, "a")
    b, _ = await make(store, "b")
    counts = await store.counts()
    # Three shared files, plus one avatar.json each (their names differ).
    assert counts["blobs"] == 5 and counts["avatar_files"] == 8
    assert await store.delete_avatar(a)
    assert (await store.counts())["blobs"] == 4
    assert await store.delete_avatar(b)
    assert not await store.delete_avatar(b)
    counts = await store.counts()
    assert counts["blobs"] == counts["avatar_files"] == counts["avatars"] == 0


async def test_replace_files_swaps_links_and_recomposes_avatar_json(store: Store) -> None:
    a, _ = await make(store)
    old = await store.get_avatar(a)
    assert old is not None
    new = await store.replace_files(a, {"closed.png": b"other"}, uvset={"u": 2})
    assert new is not None and new.uvset == {"u": 2}
    assert new.files["closed.png"] != old.files["closed.png"]
    assert new.files["avatar.json"] != old.files["avatar.json"]
    assert new.files["texture.png"] == old.files["texture.png"]
    assert await store.blob(old.files["closed.png"]) is None  # unlinked, so dropped
    assert await store.replace_files("ghost", {"closed.png": b"x"}) is None


async def test_rooms(store: Store) -> None:
    room, key = await store.create_room("r", 7)
    assert await store.room_key_matches(room.id, key)
    assert not await store.room_key_matches(room.id, "no")
    info = await store.room(room.id)
    assert info is not None and info.max_members == 7 and info.library_version
    await store.create_room("fixed", 3, room_id="fixed")
    with pytest.raises(Conflict):
        await store.create_room("again", 3, room_id="fixed")
    assert [r.id for r in await store.list_rooms()] == [room.id, "fixed"]
    assert await store.room("ghost") is None


async def test_expressions(store: Store) -> None:
    base = await store.library()
    lib = await store.add_expression("wry", {"lips_press": 1.0}, swell=0.0, wrinkle=0.2)
    assert lib.names[-1] == "wry" and lib.version != base.version
    assert await store.custom_expressions() == ["wry"]
    with pytest.raises(ExpressionError):
        await store.add_expression("wry", {}, swell=0.0, wrinkle=0.0)
    with pytest.raises(ExpressionError):
        await store.add_expression("odd", {"nope": 1.0}, swell=0.0, wrinkle=0.0)
    assert (await store.counts())["expressions"] == 1
