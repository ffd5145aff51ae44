"""The store's tables (SQLAlchemy 2 declarative). Avatars own named files; a file's bytes
live once in ``blobs`` under their SHA-256 (content-addressed, shared between avatars),
and ``avatar_files`` links the two. Rooms keep only a digest of their key; avatars only a
digest of their owner token. ``expressions`` holds the server-wide user-defined
expressions, appended to the shipped library in id order. ``manifests`` holds each
avatar's asset maps as the v5 Roster names them. The schema itself is created by
the Alembic migrations beside this module; keep the two in step."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class Base(DeclarativeBase):
    pass


class AvatarRow(Base):
    __tablename__ = "avatars"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    owner_digest: Mapped[str] = mapped_column(String(64), index=True)
    created: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    texture_w: Mapped[int] = mapped_column(Integer)
    texture_h: Mapped[int] = mapped_column(Integer)
    uvset: Mapped[dict[str, Any]] = mapped_column(JSON)
    # avatar.json without its 'files' map (that is derived from avatar_files)
    meta: Mapped[dict[str, Any]] = mapped_column(JSON)


class BlobRow(Base):
    __tablename__ = "blobs"

    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    media_type: Mapped[str] = mapped_column(String(64))
    size: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class AvatarFileRow(Base):
    __tablename__ = "avatar_files"

    avatar_id: Mapped[str] = mapped_column(
        String(32), ForeignKey("avatars.id", ondelete="CASCADE"), primary_key=True
    )
    name: Mapped[str] = mapped_column(String(32), primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64), ForeignKey("blobs.sha256"), index=True)


class ManifestRow(Base):
    """An avatar's v5 asset manifests (``mien_protocol.manifest``): its {name: url} map as
    one content-addressed JSON file, served at ``/assets/<sha256>`` as blobs are, so a
    Roster entry names one URL. An avatar keeps every manifest it had (a Roster already
    sent may name an older one; each is ~1 kB) until it is deleted."""

    __tablename__ = "manifests"

    avatar_id: Mapped[str] = mapped_column(
        String(32), ForeignKey("avatars.id", ondelete="CASCADE"), primary_key=True
    )
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True, index=True)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class RoomRow(Base):
    __tablename__ = "rooms"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    key_digest: Mapped[str] = mapped_column(String(64))
    max_members: Mapped[int] = mapped_column(Integer)
    created: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class ExpressionRow(Base):
    __tablename__ = "expressions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(32), unique=True)
    cues: Mapped[dict[str, float]] = mapped_column(JSON)
    swell: Mapped[float] = mapped_column(Float)
    wrinkle: Mapped[float] = mapped_column(Float)
    created: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    # the avatar whose owner token added it (None: stored by a server before owners)
    owner: Mapped[str | None] = mapped_column(String(32), nullable=True, index=True)


class TokenRevocationRow(Base):
    """A revoked token (``jti`` set) or a room-wide revocation of every token issued
    before ``not_before`` (``jti`` null). ``id`` orders them, so every node can ask for
    the ones made since it last looked; a row is dropped after ``expires`` (by then no
    token it can refuse is still alive: tokens live at most jwt_max_lifetime_s)."""

    __tablename__ = "token_revocations"
    __table_args__ = (UniqueConstraint("room_id", "jti", name="uq_token_revocations_room_jti"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    room_id: Mapped[str] = mapped_column(String(32), index=True)
    jti: Mapped[str | None] = mapped_column(String(64), nullable=True)
    not_before: Mapped[float | None] = mapped_column(Float, nullable=True)
    created: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    expires: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)
