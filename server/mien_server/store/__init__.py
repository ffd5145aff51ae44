"""The embedded store: SQLAlchemy (async) tables, the ``Store`` repository that implements
the realtime side's ``Directory``, and Alembic migrations run at start-up."""

from mien_server.store.repository import AvatarRecord, Blob, RoomRecord, Store

__all__ = ["AvatarRecord", "Blob", "RoomRecord", "Store"]
