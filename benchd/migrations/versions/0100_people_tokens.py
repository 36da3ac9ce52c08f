"""People's API tokens with roles (issue 13 item 3): table ``tokens``.

Only an argon2 hash of each token is stored.  A database without the table (every earlier
revision) gains it empty: the bench stays in single-token mode until `benchd token add`.

Revision ID: 0100_people_tokens
Revises: 0003_solve_queue
Create Date: 2026-12-20
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0100_people_tokens"
down_revision = "0003_solve_queue"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # like 0001: a database whose revision was lost (stamped anew) may have the table
    if "tokens" in sa.inspect(op.get_bind()).get_table_names():
        return
    op.create_table(
        "tokens",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("roles", sa.JSON, nullable=False),
        sa.Column("hash", sa.String(200), nullable=False),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("created_by", sa.String(200), nullable=False),
        sa.Column("revoked_at", sa.Float, nullable=True),
        sa.Column("revoked_by", sa.String(200), nullable=True),
    )
    op.create_index("ix_tokens_name", "tokens", ["name"])


def downgrade() -> None:
    op.drop_index("ix_tokens_name", table_name="tokens")
    op.drop_table("tokens")
