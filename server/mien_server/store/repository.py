"""The store: every query the server makes, behind one class. ``Store`` implements the
realtime side's ``Directory`` contract (``room``, ``avatar``) and the REST side's needs.

Invariants: an avatar's row, its file links and their blobs are written in one
transaction, so an acknowledged avatar is always complete and a failed or interrupted
write leaves nothing; blobs no longer linked are removed in the transaction that
unlinked them. The SQL is portable (SQLAlchemy core/ORM, no SQLite-only statements);
SQLite is tuned at connect time (WAL, ``synchronous=FULL``, foreign keys on)."""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import secrets
import time
from collections.abc import AsyncIterator, Callable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import Text, cast, delete, event, exists, func, select, text
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.engine import make_url
from sqlalchemy.exc import IntegrityError
from sqlalchemy.ext.asyncio import (
    AsyncEngine,
    AsyncSession,
    async_sessionmaker,
    create_async_engine,
)

from mien_face.expressions import MAX_EXPRESSIONS, ExpressionLibrary, default_library
from mien_protocol import safejson
from mien_protocol.manifest import is_asset_url, manifest_bytes
from mien_server import auth
from mien_server.directory import AvatarInfo, Revocation, RoomInfo
from mien_server.errors import Conflict
from mien_server.store import migrate
from mien_server.store.tables import (
    AvatarFileRow,
    AvatarRow,
    BlobRow,
    ExpressionRow,
    ManifestRow,
    RoomRow,
    TokenRevocationRow,
)

_UPSERT: dict[str, Any] = {"sqlite": sqlite.insert, "postgresql": postgresql.insert}
#: A stored avatar's JSON columns nest a few levels (uvset.json's steps are the deepest).
STORED_JSON_DEPTH = 32
MEDIA_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".json": "application/json"}


def media_type(name: str) -> str:
    return MEDIA_TYPES.get(Path(name).suffix, "application/octet-stream")


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def asset_path(sha: str) -> str:
    return f"/assets/{sha}"


def compose_avatar_json(meta: Mapping[str, Any], hashes: Mapping[str, str]) -> bytes:
    """avatar.json as ``Bundle.files`` writes it: the meta plus the other files' hashes."""
    doc = dict(meta)
    doc["files"] = {k: v for k, v in sorted(hashes.items()) if k != "avatar.json"}
    return (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode()


def _utc(t: datetime) -> datetime:
    # SQLite hands back naive datetimes; every stored time is UTC.
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _now() -> datetime:
    return datetime.now(UTC)


def new_id() -> str:
    """A short URL-safe id (64 random bits)."""
    return secrets.token_urlsafe(8)


@dataclass(frozen=True, slots=True)
class AvatarRecord:
    id: str
    name: str
    created: datetime
    texture_size: tuple[int, int]
    uvset: dict[str, Any]
    meta: dict[str, Any]
    files: dict[str, str]  # file name -> sha256
    # why the row's JSON columns could not be read (then uvset/meta are {}): a row written
    # by an older server, or by hand; the routes refuse to serve it but can delete it
    problem: str | None = None

    def assets(self) -> dict[str, str]:
        return {name: asset_path(sha) for name, sha in sorted(self.files.items())}


@dataclass(frozen=True, slots=True)
class RoomRecord:
    id: str
    name: str
    max_members: int
    created: datetime


@dataclass(frozen=True, slots=True)
class Blob:
    sha256: str
    media_type: str
    data: bytes


class Store:
    """Open with ``await store.open()`` (creates the engine, runs migrations), close with
    ``await store.close()``."""

    def __init__(self, url: str, *, connect_args: dict[str, Any] | None = None) -> None:
        self.url = url
        self._connect_args = connect_args or {}
        self._engine: AsyncEngine | None = None
        self._sessions: async_sessionmaker[AsyncSession] | None = None
        # SQLite has one writer; queueing writers here rather than in SQLite's busy
        # handler keeps them fair and never surfaces SQLITE_BUSY to a client.
        self._write_lock = asyncio.Lock()
        self._library: tuple[tuple[str, ...], ExpressionLibrary] | None = None

    # -- life cycle ------------------------------------------------------------------

    async def open(self) -> None:
        url = make_url(self.url)
        is_sqlite = url.get_backend_name() == "sqlite"
        if is_sqlite and url.database and url.database != ":memory:":
            Path(url.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_async_engine(self.url, connect_args=self._connect_args)
        if is_sqlite:
            event.listen(engine.sync_engine, "connect", _sqlite_pragmas)
        self._engine = engine
        self._sessions = async_sessionmaker(engine, expire_on_commit=False)
        await migrate.upgrade(engine)

    async def close(self) -> None:
        if self._engine is not None:
            await self._engine.dispose()
            self._engine = None
            self._sessions = None

    @property
    def engine(self) -> AsyncEngine:
        if self._engine is None:
            raise ConnectionError("the store is not open")
        return self._engine

    @contextlib.asynccontextmanager
    async def _read(self) -> AsyncIterator[AsyncSession]:
        if self._sessions is None:
            raise ConnectionError("the store is not open")
        async with self._sessions() as session:
            yield session

    @contextlib.asynccontextmanager
    async def _write(self) -> AsyncIterator[AsyncSession]:
        """One transaction: committed when the block ends, rolled back on any error."""
        if self._sessions is None:
            raise ConnectionError("the store is not open")
        async with self._write_lock, self._sessions() as session, session.begin():
            yield session

    async def ping(self) -> None:
        async with self._read() as s:
            await s.execute(text("SELECT 1"))

    async def counts(self) -> dict[str, int]:
        """Rows per table (tests and /healthz-style diagnostics)."""
        out: dict[str, int] = {}
        async with self._read() as s:
            for name, table in (
                ("avatars", AvatarRow),
                ("blobs", BlobRow),
                ("avatar_files", AvatarFileRow),
                ("rooms", RoomRow),
                ("expressions", ExpressionRow),
                ("token_revocations", TokenRevocationRow),
                ("manifests", ManifestRow),
            ):
                out[name] = int(
                    (await s.execute(select(func.count()).select_from(table))).scalar_one()
                )
        return out

    # -- blobs -----------------------------------------------------------------------

    @staticmethod
    async def _put_blobs(s: AsyncSession, files: Mapping[str, bytes]) -> dict[str, str]:
        """Insert the files' bytes (each at most once); returns name -> sha256."""
        hashes = {name: sha256(data) for name, data in files.items()}
        want = set(hashes.values())
        have = set(
            (await s.execute(select(BlobRow.sha256).where(BlobRow.sha256.in_(want)))).scalars()
        )
        by_sha = {hashes[n]: n for n in files}
        rows = [
            {
                "sha256": sha,
                "media_type": media_type(by_sha[sha]),
                "size": len(files[by_sha[sha]]),
                "data": files[by_sha[sha]],
            }
            for sha in sorted(want - have)
        ]
        if not rows:
            return hashes
        dialect = s.get_bind().dialect.name
        if dialect in _UPSERT:
            # Another writer (another node) may store the same bytes meanwhile: same key,
            # same bytes, so keeping theirs is right.
            stmt = _UPSERT[dialect](BlobRow).on_conflict_do_nothing(index_elements=["sha256"])
            await s.execute(stmt, rows)
        else:
            s.add_all(BlobRow(**row) for row in rows)
            await s.flush()
        return hashes

    @staticmethod
    async def _drop_orphans(s: AsyncSession, candidates: set[str]) -> None:
        if not candidates:
            return
        linked = exists().where(AvatarFileRow.sha256 == BlobRow.sha256)
        await s.execute(delete(BlobRow).where(BlobRow.sha256.in_(candidates), ~linked))

    async def blob(self, sha: str) -> Blob | None:
        """The bytes at ``/assets/<sha>``: a file's, or else an avatar's manifest."""
        async with self._read() as s:
            row = await s.get(BlobRow, sha)
            if row is not None:
                return Blob(row.sha256, row.media_type, row.data)
            data = (
                await s.execute(select(ManifestRow.data).where(ManifestRow.sha256 == sha).limit(1))
            ).scalar_one_or_none()
            return None if data is None else Blob(sha, "application/json", data)

    # -- manifests (protocol v5) -----------------------------------------------------

    @staticmethod
    async def _put_manifest(s: AsyncSession, avatar_id: str, hashes: Mapping[str, str]) -> str:
        """Store the manifest of the avatar's files (name -> sha256), once; returns its
        URL (what a v5 Roster names: the same URL on every node, from the files alone)."""
        data = manifest_bytes({n: asset_path(h) for n, h in hashes.items()})
        sha = sha256(data)
        dialect = s.get_bind().dialect.name
        row = {"avatar_id": avatar_id, "sha256": sha, "data": data}
        if dialect in _UPSERT:
            stmt = _UPSERT[dialect](ManifestRow).on_conflict_do_nothing(
                index_elements=["avatar_id", "sha256"]
            )
            await s.execute(stmt, [row])
        elif await s.get(ManifestRow, (avatar_id, sha)) is None:
            s.add(ManifestRow(**row))
            await s.flush()
        return asset_path(sha)

    async def put_manifest(self, avatar_id: str, assets: Mapping[str, str]) -> str | None:
        """Directory contract: make sure the manifest of ``assets`` (the avatar's {name:
        url} map, as ``avatar`` gives it) is stored, for the v5 Rosters that name it;
        idempotent, a read when it is there. Returns its URL; None when the avatar is
        gone, or ``assets`` are not content-addressed (nothing to store)."""
        if not all(is_asset_url(url) for url in assets.values()):
            return None
        hashes = {name: url[len("/assets/") :] for name, url in assets.items()}
        data = manifest_bytes(assets)
        sha = sha256(data)
        async with self._read() as s:
            if await s.get(ManifestRow, (avatar_id, sha)) is not None:
                return asset_path(sha)
        try:
            async with self._write() as s:
                if await s.get(AvatarRow, avatar_id) is None:
                    return None
                return await self._put_manifest(s, avatar_id, hashes)
        except IntegrityError:  # the avatar was deleted meanwhile
            return None

    # -- avatars ---------------------------------------------------------------------

    async def create_avatar(
        self,
        name: str,
        files: Mapping[str, bytes],
        *,
        uvset: dict[str, Any],
        meta: dict[str, Any],
        texture_size: tuple[int, int],
        mint_token: Callable[[str], str] | None = None,
    ) -> tuple[AvatarRecord, str]:
        """Store an avatar and every file of its bundle in one transaction. ``files``
        excludes avatar.json (composed here from ``meta``). Returns (record, owner token):
        ``mint_token(avatar_id)``'s (the REST API binds it to the id), else a random one."""
        avatar_id = new_id()
        token = mint_token(avatar_id) if mint_token is not None else auth.new_secret()
        meta = {k: v for k, v in meta.items() if k != "files"}
        meta["name"] = name
        async with self._write() as s:
            hashes = await self._put_blobs(s, files)
            doc = compose_avatar_json(meta, hashes)
            hashes.update(await self._put_blobs(s, {"avatar.json": doc}))
            s.add(
                AvatarRow(
                    id=avatar_id,
                    name=name,
                    owner_digest=auth.digest(token),
                    created=_now(),
                    texture_w=texture_size[0],
                    texture_h=texture_size[1],
                    uvset=uvset,
                    meta=meta,
                )
            )
            await s.flush()
            s.add_all(
                AvatarFileRow(avatar_id=avatar_id, name=n, sha256=h) for n, h in hashes.items()
            )
            await s.flush()
            await self._put_manifest(s, avatar_id, hashes)
        record = await self.get_avatar(avatar_id)
        assert record is not None
        return record, token

    async def _files_of(self, s: AsyncSession, ids: list[str]) -> dict[str, dict[str, str]]:
        out: dict[str, dict[str, str]] = {i: {} for i in ids}
        rows = await s.execute(
            select(AvatarFileRow.avatar_id, AvatarFileRow.name, AvatarFileRow.sha256).where(
                AvatarFileRow.avatar_id.in_(ids)
            )
        )
        for avatar_id, name, sha in rows:
            out[avatar_id][name] = sha
        return out

    # An avatar row with its JSON columns as text, parsed by ``_record``: a column that
    # does not parse (or nests absurdly deep) marks that one record, never the query.
    _AVATAR_COLUMNS = (
        AvatarRow.id,
        AvatarRow.name,
        AvatarRow.created,
        AvatarRow.texture_w,
        AvatarRow.texture_h,
        cast(AvatarRow.uvset, Text),
        cast(AvatarRow.meta, Text),
    )

    @staticmethod
    def _record(row: Any, files: dict[str, str]) -> AvatarRecord:
        avatar_id, name, created, w, h, uvset_text, meta_text = row
        docs: list[dict[str, Any]] = []
        problem = None
        for column, text_value in (("uvset", uvset_text), ("meta", meta_text)):
            try:
                doc = safejson.loads(text_value or "", max_depth=STORED_JSON_DEPTH)
            except ValueError as e:
                doc, problem = {}, problem or f"its {column} column is not JSON ({e})"
            if not isinstance(doc, dict):
                doc, problem = {}, problem or f"its {column} column is not a JSON object"
            docs.append(doc)
        return AvatarRecord(
            id=avatar_id,
            name=str(name),
            created=_utc(created),
            texture_size=(int(w), int(h)),
            uvset=docs[0],
            meta=docs[1],
            files=files,
            problem=problem,
        )

    async def get_avatar(self, avatar_id: str) -> AvatarRecord | None:
        async with self._read() as s:
            row = (
                await s.execute(select(*self._AVATAR_COLUMNS).where(AvatarRow.id == avatar_id))
            ).one_or_none()
            if row is None:
                return None
            files = await self._files_of(s, [avatar_id])
            return self._record(row, files[avatar_id])

    async def list_avatars(self, *, limit: int = 100, offset: int = 0) -> list[AvatarRecord]:
        async with self._read() as s:
            rows = list(
                await s.execute(
                    select(*self._AVATAR_COLUMNS)
                    .order_by(AvatarRow.created, AvatarRow.id)
                    .limit(limit)
                    .offset(offset)
                )
            )
            files = await self._files_of(s, [r[0] for r in rows])
            return [self._record(r, files[r[0]]) for r in rows]

    async def owner_matches(self, avatar_id: str, token: str) -> bool | None:
        """None: no such avatar; else whether ``token`` is its owner token."""
        async with self._read() as s:
            found = (
                await s.execute(select(AvatarRow.owner_digest).where(AvatarRow.id == avatar_id))
            ).scalar_one_or_none()
        if found is None:
            return None
        return secrets.compare_digest(found, auth.digest(token))

    async def delete_avatar(self, avatar_id: str) -> bool:
        async with self._write() as s:
            shas = set(
                (
                    await s.execute(
                        select(AvatarFileRow.sha256).where(AvatarFileRow.avatar_id == avatar_id)
                    )
                ).scalars()
            )
            await s.execute(delete(AvatarFileRow).where(AvatarFileRow.avatar_id == avatar_id))
            await s.execute(delete(ManifestRow).where(ManifestRow.avatar_id == avatar_id))
            # its expressions go with it (no one else could delete them)
            await s.execute(delete(ExpressionRow).where(ExpressionRow.owner == avatar_id))
            gone = await s.execute(delete(AvatarRow).where(AvatarRow.id == avatar_id))
            await self._drop_orphans(s, shas)
            return bool(getattr(gone, "rowcount", 0))

    async def replace_files(
        self, avatar_id: str, files: Mapping[str, bytes], *, uvset: dict[str, Any] | None = None
    ) -> AvatarRecord | None:
        """Replace some of an avatar's files (and its UV set) in one transaction;
        avatar.json is recomposed. None when the avatar does not exist."""
        async with self._write() as s:
            row = await s.get(AvatarRow, avatar_id)
            if row is None:
                return None
            current = (await self._files_of(s, [avatar_id]))[avatar_id]
            new = await self._put_blobs(s, files)
            merged = {**current, **new}
            doc = compose_avatar_json(row.meta, merged)
            merged.update(await self._put_blobs(s, {"avatar.json": doc}))
            changed = {n: h for n, h in merged.items() if current.get(n) != h}
            if changed:
                await s.execute(
                    delete(AvatarFileRow).where(
                        AvatarFileRow.avatar_id == avatar_id, AvatarFileRow.name.in_(changed)
                    )
                )
                await s.flush()
                s.add_all(
                    AvatarFileRow(avatar_id=avatar_id, name=n, sha256=h) for n, h in changed.items()
                )
            if uvset is not None:
                row.uvset = uvset
            await s.flush()
            if changed:  # a new asset map: its manifest, beside the ones it had
                await self._put_manifest(s, avatar_id, merged)
            await self._drop_orphans(s, {current[n] for n in changed if n in current})
        return await self.get_avatar(avatar_id)

    async def avatar(self, avatar_id: str) -> AvatarInfo | None:
        """Directory contract: name and asset URLs."""
        rec = await self.get_avatar(avatar_id)
        return None if rec is None else AvatarInfo(id=rec.id, name=rec.name, assets=rec.assets())

    # -- rooms -----------------------------------------------------------------------

    async def create_room(
        self, name: str, max_members: int, *, room_id: str | None = None
    ) -> tuple[RoomRecord, str]:
        """Returns (record, room key); the key is kept only as a digest."""
        key = auth.new_secret()
        rid = room_id or new_id()
        try:
            async with self._write() as s:
                s.add(
                    RoomRow(
                        id=rid,
                        name=name,
                        key_digest=auth.digest(key),
                        max_members=max_members,
                        created=_now(),
                    )
                )
        except IntegrityError:
            raise Conflict(f"room {rid!r} already exists", code="duplicate") from None
        room = await self.get_room(rid)
        assert room is not None
        return room, key

    async def get_room(self, room_id: str) -> RoomRecord | None:
        async with self._read() as s:
            row = await s.get(RoomRow, room_id)
            return (
                None
                if row is None
                else RoomRecord(row.id, row.name, row.max_members, _utc(row.created))
            )

    async def list_rooms(self, *, limit: int = 100, offset: int = 0) -> list[RoomRecord]:
        async with self._read() as s:
            rows = (
                await s.execute(
                    select(RoomRow)
                    .order_by(RoomRow.created, RoomRow.id)
                    .limit(limit)
                    .offset(offset)
                )
            ).scalars()
            return [RoomRecord(r.id, r.name, r.max_members, _utc(r.created)) for r in rows]

    async def room_key_matches(self, room_id: str, key: str) -> bool:
        async with self._read() as s:
            found = (
                await s.execute(select(RoomRow.key_digest).where(RoomRow.id == room_id))
            ).scalar_one_or_none()
        return found is not None and secrets.compare_digest(found, auth.digest(key))

    async def room(self, room_id: str) -> RoomInfo | None:
        """Directory contract: the room and the expression library version in force."""
        rec = await self.get_room(room_id)
        if rec is None:
            return None
        lib = await self.library()
        return RoomInfo(
            id=rec.id, name=rec.name, max_members=rec.max_members, library_version=lib.version
        )

    # -- token revocations -------------------------------------------------------------

    async def revoke_token(
        self, room_id: str, jti: str, *, keep_s: float, now: float | None = None
    ) -> Revocation:
        """Revoke one token of ``room_id`` by its jti (idempotent: revoking it again
        returns the first revocation). Kept ``keep_s`` seconds (the longest a token lives)."""
        t = time.time() if now is None else now
        async with self._write() as s:
            await self._drop_expired_revocations(s, t)
            row = (
                await s.execute(
                    select(TokenRevocationRow).where(
                        TokenRevocationRow.room_id == room_id, TokenRevocationRow.jti == jti
                    )
                )
            ).scalar_one_or_none()
            if row is None:
                row = TokenRevocationRow(
                    room_id=room_id,
                    jti=jti,
                    not_before=None,
                    created=datetime.fromtimestamp(t, UTC),
                    expires=datetime.fromtimestamp(t + keep_s, UTC),
                )
                s.add(row)
                await s.flush()
            return Revocation(row.id, row.room_id, row.jti, row.not_before)

    async def revoke_room_tokens(
        self, room_id: str, *, keep_s: float, now: float | None = None
    ) -> Revocation:
        """Revoke every token of ``room_id`` issued before now (their iat < now)."""
        t = time.time() if now is None else now
        async with self._write() as s:
            await self._drop_expired_revocations(s, t)
            row = TokenRevocationRow(
                room_id=room_id,
                jti=None,
                not_before=t,
                created=datetime.fromtimestamp(t, UTC),
                expires=datetime.fromtimestamp(t + keep_s, UTC),
            )
            s.add(row)
            await s.flush()
            return Revocation(row.id, row.room_id, None, t)

    @staticmethod
    async def _drop_expired_revocations(s: AsyncSession, t: float) -> None:
        await s.execute(
            delete(TokenRevocationRow).where(
                TokenRevocationRow.expires < datetime.fromtimestamp(t, UTC)
            )
        )

    async def token_refusal(self, room_id: str, jti: str, issued_at: float) -> str | None:
        """Directory contract: why a token (its room, jti, iat) is revoked, or None."""
        async with self._read() as s:
            rows = (
                await s.execute(
                    select(TokenRevocationRow.jti, TokenRevocationRow.not_before).where(
                        TokenRevocationRow.room_id == room_id,
                        (TokenRevocationRow.jti == jti)
                        | (
                            TokenRevocationRow.jti.is_(None)
                            & (TokenRevocationRow.not_before > issued_at)
                        ),
                    )
                )
            ).all()
        if not rows:
            return None
        if any(r.jti == jti for r in rows):
            return "token revoked"
        return "token revoked (room-wide)"

    async def revocations_since(self, cursor: int | None) -> tuple[int, list[Revocation]]:
        """Directory contract: the revocations made after ``cursor`` (None: none, just
        the cursor to start from) and the new cursor."""
        async with self._read() as s:
            if cursor is None:
                last = (await s.execute(select(func.max(TokenRevocationRow.id)))).scalar_one()
                return int(last or 0), []
            rows = (
                await s.execute(
                    select(TokenRevocationRow)
                    .where(TokenRevocationRow.id > cursor)
                    .order_by(TokenRevocationRow.id)
                    .limit(1000)
                )
            ).scalars()
            out = [Revocation(r.id, r.room_id, r.jti, r.not_before) for r in rows]
        return (out[-1].id if out else cursor), out

    # -- expressions -----------------------------------------------------------------

    async def _custom_rows(self) -> list[ExpressionRow]:
        async with self._read() as s:
            return list(
                (await s.execute(select(ExpressionRow).order_by(ExpressionRow.id))).scalars()
            )

    @staticmethod
    def _compile(rows: list[ExpressionRow]) -> ExpressionLibrary:
        return default_library().with_expressions(
            (r.name, dict(r.cues), r.swell, r.wrinkle, 0.0) for r in rows
        )

    async def library(self) -> ExpressionLibrary:
        """The server-wide library: the shipped one plus user-defined expressions."""
        rows = await self._custom_rows()
        names = tuple(r.name for r in rows)
        if self._library is None or self._library[0] != names:
            self._library = (names, self._compile(rows))
        return self._library[1]

    async def custom_expressions(self) -> list[str]:
        return [r.name for r in await self._custom_rows()]

    async def expression_owners(self) -> dict[str, str | None]:
        """Custom expression name -> the avatar that owns it (None: stored before owners)."""
        return {r.name: r.owner for r in await self._custom_rows()}

    async def avatar_of_token(self, token: str) -> str | None:
        """The avatar whose owner token ``token`` is, or None."""
        async with self._read() as s:
            found = (
                await s.execute(
                    select(AvatarRow.id).where(AvatarRow.owner_digest == auth.digest(token))
                )
            ).scalar_one_or_none()
        return found

    async def add_expression(
        self,
        name: str,
        cues: dict[str, float],
        *,
        swell: float,
        wrinkle: float,
        owner: str | None = None,
        quota: int | None = None,
    ) -> ExpressionLibrary:
        """Validate against the current library (ExpressionError on a bad or duplicate
        one, Conflict on a full library or an owner at its ``quota``) and store it as
        ``owner``'s (an avatar id)."""
        try:
            async with self._write() as s:
                rows = list(
                    (await s.execute(select(ExpressionRow).order_by(ExpressionRow.id))).scalars()
                )
                if owner is not None and quota is not None:
                    mine = sum(r.owner == owner for r in rows)
                    if mine >= quota:
                        raise Conflict(
                            f"avatar {owner!r} owns {mine} expressions, its quota; "
                            "delete one first (DELETE /api/expressions/{name})",
                            code="quota",
                        )
                names = tuple(r.name for r in rows)
                cached = self._library
                lib = cached[1] if cached and cached[0] == names else self._compile(rows)
                if lib.count >= MAX_EXPRESSIONS:
                    raise Conflict(
                        f"the expression library is full ({MAX_EXPRESSIONS} expressions)",
                        code="library_full",
                    )
                new = lib.with_expression(name, cues, swell=swell, wrinkle=wrinkle)
                s.add(
                    ExpressionRow(
                        name=name,
                        cues=dict(cues),
                        swell=swell,
                        wrinkle=wrinkle,
                        created=_now(),
                        owner=owner,
                    )
                )
        except IntegrityError:
            raise Conflict(f"expression {name!r} already exists", code="duplicate") from None
        # library() checks the names against the table before it trusts this
        self._library = ((*names, name), new)
        return await self.library()

    async def delete_expression(self, name: str, owner: str | None) -> str:
        """Delete custom expression ``name`` if ``owner`` (an avatar id; None: the
        operator, any owner) owns it. -> "deleted", "missing" or "not_owner"."""
        async with self._write() as s:
            row = (
                await s.execute(select(ExpressionRow).where(ExpressionRow.name == name))
            ).scalar_one_or_none()
            if row is None:
                return "missing"
            if owner is not None and row.owner != owner:
                return "not_owner"
            await s.execute(delete(ExpressionRow).where(ExpressionRow.id == row.id))
        return "deleted"


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    cur = dbapi_connection.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=FULL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=10000")
    cur.close()
