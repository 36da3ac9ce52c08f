"""bench_id on what a bench records: datasets, transitions, audit; and on solves (the bench
that submitted it).  Existing rows get the bench id of the settings ``benchd db upgrade``
runs with (``bench_id``, default "bench-1"): the bench that recorded them.

Revision ID: 0002_bench_id
Revises: 0001
Create Date: 2026-12-20
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import context, op

revision = "0002_bench_id"
down_revision = "0001"
branch_labels = None
depends_on = None

TABLES = ("datasets", "transitions", "audit", "solves")
DEFAULT_BENCH = "bench-1"  # settings.Settings.bench_id's default


def upgrade() -> None:
    bench = context.config.attributes.get("bench_id") or DEFAULT_BENCH
    for table in TABLES:
        op.add_column(table, sa.Column("bench_id", sa.String(100), nullable=True))
        op.execute(sa.text(f"UPDATE {table} SET bench_id = :b").bindparams(b=bench))
        # NOT NULL once filled (SQLite: batch mode rebuilds the table, rows copied).
        with op.batch_alter_table(table) as b:
            b.alter_column("bench_id", existing_type=sa.String(100), nullable=False)
    op.create_index("ix_datasets_bench_state", "datasets", ["bench_id", "state"])


def downgrade() -> None:
    op.drop_index("ix_datasets_bench_state", "datasets")
    for table in TABLES:
        with op.batch_alter_table(table) as b:
            b.drop_column("bench_id")
