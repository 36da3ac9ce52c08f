"""The schema of release 0.1.0 (before Alembic): imus, campaigns, datasets, transitions,
solves, audit, certificates, exactly as ``create_all`` made them.

A database of that release has no ``alembic_version`` table; ``benchd db upgrade`` runs this
revision on it, which creates only the tables it lacks (as ``create_all`` did at start-up
before) and leaves existing tables and rows alone, then the later revisions.  The tables are
frozen copies here, never imported from benchd.schema (which moves on).

Revision ID: 0001
Revises:
Create Date: 2026-12-20
"""

from __future__ import annotations

from collections.abc import Callable

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def _imus() -> None:
    op.create_table(
        "imus",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("serial", sa.String(200), nullable=False, unique=True),
        sa.Column("model", sa.String(200), nullable=False),
        sa.Column("created_at", sa.Float, nullable=False),
    )


def _campaigns() -> None:
    op.create_table(
        "campaigns",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("imu_id", sa.Integer, sa.ForeignKey("imus.id"), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("site", sa.JSON, nullable=False),
        sa.Column("plates", sa.JSON, nullable=False),
        sa.Column("initial_calibration", sa.JSON, nullable=False),
        sa.Column("noise", sa.JSON, nullable=False),
        sa.Column("sample_kind", sa.String(20), nullable=False),
        sa.Column("sample_rate_hz", sa.Float, nullable=False),
        sa.Column("spec", sa.JSON, nullable=False),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("created_by", sa.String(200), nullable=False),
    )


def _datasets() -> None:
    op.create_table(
        "datasets",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("campaign_id", sa.Integer, sa.ForeignKey("campaigns.id"), nullable=False),
        sa.Column("plate", sa.String(200), nullable=False),
        sa.Column("state", sa.String(20), nullable=False),
        sa.Column("reason", sa.Text, nullable=False),
        sa.Column("counts", sa.JSON, nullable=False),
        sa.Column("quality", sa.JSON, nullable=False),
        sa.Column("sample_path", sa.Text, nullable=True),
        sa.Column("n_samples", sa.Integer, nullable=False),
        sa.Column("checksum", sa.String(64), nullable=True),
        sa.Column("start_device_t", sa.Float, nullable=True),
        sa.Column("end_device_t", sa.Float, nullable=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("updated_at", sa.Float, nullable=False),
        sa.Column("sealed_at", sa.Float, nullable=True),
        sa.Column("created_by", sa.String(200), nullable=False),
    )
    op.create_index("ix_datasets_campaign", "datasets", ["campaign_id"])
    op.create_index("ix_datasets_state", "datasets", ["state"])


def _transitions() -> None:
    op.create_table(
        "transitions",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("dataset_id", sa.Integer, sa.ForeignKey("datasets.id"), nullable=False),
        sa.Column("seq", sa.Integer, nullable=False),
        sa.Column("device_t", sa.Float, nullable=True),
        sa.Column("host_t", sa.Float, nullable=False),
        sa.Column("from_state", sa.String(20), nullable=False),
        sa.Column("to_state", sa.String(20), nullable=False),
        sa.Column("reason", sa.Text, nullable=False),
        sa.Column("actor", sa.String(200), nullable=False),
        sa.UniqueConstraint("dataset_id", "seq", name="uq_transitions_dataset_seq"),
    )


def _solves() -> None:
    op.create_table(
        "solves",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("campaign_id", sa.Integer, sa.ForeignKey("campaigns.id"), nullable=False),
        sa.Column("status", sa.String(20), nullable=False),
        sa.Column("progress", sa.Float, nullable=False),
        sa.Column("message", sa.Text, nullable=False),
        sa.Column("options", sa.JSON, nullable=False),
        sa.Column("inputs", sa.JSON, nullable=False),
        sa.Column("software_version", sa.String(100), nullable=False),
        sa.Column("result", sa.JSON, nullable=True),
        sa.Column("error", sa.Text, nullable=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("started_at", sa.Float, nullable=True),
        sa.Column("finished_at", sa.Float, nullable=True),
        sa.Column("created_by", sa.String(200), nullable=False),
    )
    op.create_index("ix_solves_campaign", "solves", ["campaign_id"])


def _audit() -> None:
    op.create_table(
        "audit",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("at", sa.Float, nullable=False),
        sa.Column("actor", sa.String(200), nullable=False),
        sa.Column("action", sa.String(100), nullable=False),
        sa.Column("target", sa.String(200), nullable=False),
        sa.Column("detail", sa.JSON, nullable=False),
    )


def _certificates() -> None:
    op.create_table(
        "certificates",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("number", sa.String(100), nullable=False, unique=True),
        sa.Column("solve_id", sa.Integer, sa.ForeignKey("solves.id"), nullable=False),
        sa.Column("campaign_id", sa.Integer, sa.ForeignKey("campaigns.id"), nullable=False),
        sa.Column("status", sa.String(20), nullable=False),
        sa.Column("valid", sa.Integer, nullable=False),
        sa.Column("verdict", sa.String(40), nullable=False),
        sa.Column("reasons", sa.JSON, nullable=False),
        sa.Column("supersedes_id", sa.Integer, sa.ForeignKey("certificates.id"),
                  nullable=True),
        sa.Column("superseded_by_id", sa.Integer, nullable=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("created_by", sa.String(200), nullable=False),
        sa.Column("reviewed_at", sa.Float, nullable=True),
        sa.Column("reviewed_by", sa.String(200), nullable=True),
        sa.Column("issued_at", sa.Float, nullable=True),
        sa.Column("issued_by", sa.String(200), nullable=True),
        sa.Column("html", sa.Text, nullable=True),
        sa.Column("sha256", sa.String(64), nullable=True),
    )
    op.create_index("ix_certificates_solve", "certificates", ["solve_id"])


# In foreign-key order.
TABLES: dict[str, Callable[[], None]] = {
    "imus": _imus, "campaigns": _campaigns, "datasets": _datasets,
    "transitions": _transitions, "solves": _solves, "audit": _audit,
    "certificates": _certificates,
}


def upgrade() -> None:
    existing = set(sa.inspect(op.get_bind()).get_table_names())
    for name, create in TABLES.items():
        if name not in existing:
            create()


def downgrade() -> None:
    for name in reversed(list(TABLES)):
        op.drop_table(name)
