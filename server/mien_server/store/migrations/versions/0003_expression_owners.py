"""Expression owners: each user-defined expression belongs to the avatar whose owner token
added it (``expressions.owner``; null for the ones an older server stored), and avatars
are found by their owner token's digest (an index on ``avatars.owner_digest``).

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision: str | None = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("expressions", sa.Column("owner", sa.String(32), nullable=True))
    op.create_index("ix_expressions_owner", "expressions", ["owner"])
    op.create_index("ix_avatars_owner_digest", "avatars", ["owner_digest"])


def downgrade() -> None:
    op.drop_index("ix_avatars_owner_digest", "avatars")
    op.drop_index("ix_expressions_owner", "expressions")
    with op.batch_alter_table("expressions") as batch:
        batch.drop_column("owner")
