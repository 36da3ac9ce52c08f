"""Database schema of the bench daemon: SQLAlchemy Core tables, portable SQLite/PostgreSQL.

Times are unix seconds (float, host clock) in ``*_at`` columns and device seconds in
``*_device_t`` columns.  Structured values (site, plates, noise model, calibration, counts,
quality figures, options, results) are JSON columns: the campaign.json field names of
:mod:`solver.io.campaign` are kept as they are, so export is a straight copy.

Tables
------
Lab-wide: ``imus``, ``campaigns``, ``solves`` and ``certificates`` (any bench or worker
reads them).  Bench-owned: every row a bench records carries the ``bench_id`` of the daemon
that wrote it (settings ``bench_id``): ``datasets`` (and so their sample files),
``transitions`` and ``audit``; a solve names the bench that submitted it.  A daemon changes
and recovers only its own bench's datasets (benchd/storage.py).

``imus``         one row per IMU serial number.
``campaigns``    IMU, site, plates, initial calibration, noise model, sample kind and rate,
                 ``spec`` = the campaign.json document without ``datasets`` (extra keys kept).
``datasets``     plate, protocol state and reason, fault counts, quality figures, sample file
                 path, sample count, sha256 checksum of the sealed sample file.
``transitions``  every protocol transition of a dataset (device time, host time, from, to,
                 reason, actor), ordered by ``seq`` within the dataset.
``solves``       status, progress, options, inputs (dataset ids + checksums), software
                 version, result JSON, error; and the queue: the job document, the worker
                 holding its lease and until when, the number of starts.
``audit``        every mutating action: time, actor, action, target, detail.
``tokens``       people's API tokens (argon2 hashes), their roles, who added/revoked them.
``certificates`` one row per certificate of a solve: number, lifecycle (draft -> reviewed ->
                 issued, who and when), validity from the result's verdict, the certificate
                 it supersedes; an issued one keeps its frozen HTML and its sha256.

Every change of these tables ships with an Alembic revision in benchd/migrations/versions
(``benchd db upgrade``; see benchd/dbmigrate.py).  An empty database is created from these
tables and stamped at the head; tests/test_migrations.py checks that the revisions build
exactly these tables, on SQLite and PostgreSQL.
"""

from __future__ import annotations

from sqlalchemy import (
    JSON,
    Column,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    UniqueConstraint,
    text,
)

metadata = MetaData()

imus = Table(
    "imus",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("serial", String(200), nullable=False, unique=True),
    Column("model", String(200), nullable=False),
    Column("created_at", Float, nullable=False),
)

campaigns = Table(
    "campaigns",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("imu_id", Integer, ForeignKey("imus.id"), nullable=False),
    Column("name", String(200), nullable=False, default=""),
    Column("site", JSON, nullable=False),
    Column("plates", JSON, nullable=False),
    Column("initial_calibration", JSON, nullable=False),
    Column("noise", JSON, nullable=False),
    Column("sample_kind", String(20), nullable=False),
    Column("sample_rate_hz", Float, nullable=False),
    Column("spec", JSON, nullable=False),
    Column("created_at", Float, nullable=False),
    Column("created_by", String(200), nullable=False),
)

datasets = Table(
    "datasets",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("campaign_id", Integer, ForeignKey("campaigns.id"), nullable=False),
    Column("plate", String(200), nullable=False),
    Column("state", String(20), nullable=False),
    Column("reason", Text, nullable=False, default=""),
    Column("counts", JSON, nullable=False),
    Column("quality", JSON, nullable=False),
    Column("sample_path", Text, nullable=True),
    Column("n_samples", Integer, nullable=False, default=0),
    Column("checksum", String(64), nullable=True),
    Column("start_device_t", Float, nullable=True),
    Column("end_device_t", Float, nullable=True),
    Column("created_at", Float, nullable=False),
    Column("updated_at", Float, nullable=False),
    Column("sealed_at", Float, nullable=True),
    Column("created_by", String(200), nullable=False),
    Column("bench_id", String(100), nullable=False),
    Index("ix_datasets_campaign", "campaign_id"),
    Index("ix_datasets_state", "state"),
    Index("ix_datasets_bench_state", "bench_id", "state"),
)

transitions = Table(
    "transitions",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("dataset_id", Integer, ForeignKey("datasets.id"), nullable=False),
    Column("seq", Integer, nullable=False),
    Column("device_t", Float, nullable=True),
    Column("host_t", Float, nullable=False),
    Column("from_state", String(20), nullable=False),
    Column("to_state", String(20), nullable=False),
    Column("reason", Text, nullable=False),
    Column("actor", String(200), nullable=False),
    Column("bench_id", String(100), nullable=False),
    UniqueConstraint("dataset_id", "seq", name="uq_transitions_dataset_seq"),
)

solves = Table(
    "solves",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("campaign_id", Integer, ForeignKey("campaigns.id"), nullable=False),
    Column("status", String(20), nullable=False),
    Column("progress", Float, nullable=False, default=0.0),
    Column("message", Text, nullable=False, default=""),
    Column("options", JSON, nullable=False),
    Column("inputs", JSON, nullable=False),
    Column("software_version", String(100), nullable=False),
    Column("result", JSON, nullable=True),
    Column("error", Text, nullable=True),
    Column("created_at", Float, nullable=False),
    Column("started_at", Float, nullable=True),
    Column("finished_at", Float, nullable=True),
    Column("created_by", String(200), nullable=False),
    Column("bench_id", String(100), nullable=False),  # the bench that submitted it
    # The queue (benchd/solve_queue.py): the worker's input, its lease, starts so far.
    Column("job", JSON, nullable=True),
    Column("lease_owner", String(200), nullable=True),
    Column("lease_until", Float, nullable=True),  # database clock, unix seconds
    Column("attempts", Integer, nullable=False, server_default=text("0")),
    Index("ix_solves_campaign", "campaign_id"),
    Index("ix_solves_status", "status"),
)

audit = Table(
    "audit",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("at", Float, nullable=False),
    Column("actor", String(200), nullable=False),
    Column("action", String(100), nullable=False),
    Column("target", String(200), nullable=False, default=""),
    Column("detail", JSON, nullable=False),
    Column("bench_id", String(100), nullable=False),
)

certificates = Table(
    "certificates",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("number", String(100), nullable=False, unique=True),
    Column("solve_id", Integer, ForeignKey("solves.id"), nullable=False),
    Column("campaign_id", Integer, ForeignKey("campaigns.id"), nullable=False),
    Column("status", String(20), nullable=False),
    Column("valid", Integer, nullable=False),  # 1: the result's verdict is "ok"
    Column("verdict", String(40), nullable=False),
    Column("reasons", JSON, nullable=False),
    Column("supersedes_id", Integer, ForeignKey("certificates.id"), nullable=True),
    Column("superseded_by_id", Integer, nullable=True),
    Column("created_at", Float, nullable=False),
    Column("created_by", String(200), nullable=False),
    Column("reviewed_at", Float, nullable=True),
    Column("reviewed_by", String(200), nullable=True),
    Column("issued_at", Float, nullable=True),
    Column("issued_by", String(200), nullable=True),
    Column("html", Text, nullable=True),  # frozen at issue
    Column("sha256", String(64), nullable=True),  # of the frozen HTML (UTF-8)
    Index("ix_certificates_solve", "solve_id"),
)

# People's tokens (issue 13): the argon2 hash only, never the token; roles as a JSON list
# (benchd.roles.ROLES); a revoked token keeps its row (the audit trail names its person).
tokens = Table(
    "tokens",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("name", String(200), nullable=False),
    Column("roles", JSON, nullable=False),
    Column("hash", String(200), nullable=False),
    Column("created_at", Float, nullable=False),
    Column("created_by", String(200), nullable=False),
    Column("revoked_at", Float, nullable=True),
    Column("revoked_by", String(200), nullable=True),
    Index("ix_tokens_name", "name"),
)

CERTIFICATE_STATUSES = ("draft", "reviewed", "issued", "superseded")

SOLVE_STATUSES = ("queued", "running", "done", "failed", "cancelled")
