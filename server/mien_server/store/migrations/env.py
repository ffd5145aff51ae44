"""Alembic environment. The server runs migrations itself at start-up
(``mien_server.store.migrate.upgrade``), handing over its open connection in
``config.attributes["connection"]``; ``alembic -x url=...`` from a shell works too."""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine

from mien_server.store.tables import Base

config = context.config
connection = config.attributes.get("connection")

if connection is not None:
    context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()
else:
    url = context.get_x_argument(as_dictionary=True).get("url") or config.get_main_option(
        "sqlalchemy.url"
    )
    engine = create_engine(str(url))
    with engine.begin() as conn:
        context.configure(connection=conn, target_metadata=Base.metadata, render_as_batch=True)
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()
