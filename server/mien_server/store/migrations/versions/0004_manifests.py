"""Asset manifests (protocol v5): each avatar's {name: url} asset map as one
content-addressed JSON file (``manifests``: avatar, SHA-256, bytes), which a v5 Roster
names instead of the map. Avatars stored before this get theirs when they next join a
room (the realtime side writes it) or change their files.

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision: str | None = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "manifests",
        sa.Column(
            "avatar_id",
            sa.String(32),
            sa.ForeignKey("avatars.id", ondelete="CASCADE"),
            primary_key=True,
        ),
        sa.Column("sha256", sa.String(64), primary_key=True),
        sa.Column("data", sa.LargeBinary, nullable=False),
    )
    op.create_index("ix_manifests_sha256", "manifests", ["sha256"])


def downgrade() -> None:
    op.drop_index("ix_manifests_sha256", "manifests")
    op.drop_table("manifests")
