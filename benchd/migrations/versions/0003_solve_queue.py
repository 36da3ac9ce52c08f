"""The solves table is the solve queue (benchd/solve_queue.py): the job a worker runs
(``job``: the solve's input document), who holds it (``lease_owner``) until when
(``lease_until``, database clock) and how many times it was started (``attempts``).

Revision ID: 0003_solve_queue
Revises: 0002_bench_id
Create Date: 2026-12-20
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003_solve_queue"
down_revision = "0002_bench_id"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("solves") as b:
        b.add_column(sa.Column("job", sa.JSON, nullable=True))
        b.add_column(sa.Column("lease_owner", sa.String(200), nullable=True))
        b.add_column(sa.Column("lease_until", sa.Float, nullable=True))
        b.add_column(sa.Column("attempts", sa.Integer, nullable=False,
                               server_default=sa.text("0")))
    op.create_index("ix_solves_status", "solves", ["status"])


def downgrade() -> None:
    op.drop_index("ix_solves_status", "solves")
    with op.batch_alter_table("solves") as b:
        for c in ("attempts", "lease_until", "lease_owner", "job"):
            b.drop_column(c)
