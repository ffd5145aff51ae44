"""Token revocations: revoked join/invite tokens by jti, and room-wide "not before" times.

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision: str | None = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "token_revocations",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("room_id", sa.String(32), nullable=False),
        sa.Column("jti", sa.String(64), nullable=True),
        sa.Column("not_before", sa.Float, nullable=True),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.Column("expires", sa.DateTime(timezone=True), nullable=False),
        sa.UniqueConstraint("room_id", "jti", name="uq_token_revocations_room_jti"),
    )
    op.create_index("ix_token_revocations_room_id", "token_revocations", ["room_id"])
    op.create_index("ix_token_revocations_expires", "token_revocations", ["expires"])


def downgrade() -> None:
    op.drop_index("ix_token_revocations_expires", "token_revocations")
    op.drop_index("ix_token_revocations_room_id", "token_revocations")
    op.drop_table("token_revocations")
