"""The previous release's database (tests/data/schema_v0/*.sql, the DDL of release 0.1.0
frozen, with one row in each table), and the migration tests' ``db_url`` fixture: an empty
database's URL on SQLite and on the real PostgreSQL server (conftest_pg), SQLite's a URL too.
test_migrations and test_migration_tokens import it (as ``migration_db_url``): in them it
overrides conftest.py's ``db_url``, which gives SQLite as None."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import MetaData, create_engine, insert, text

from benchd.storage import normalize_url

DATA = Path(__file__).resolve().parents[1] / "data" / "schema_v0"


@pytest.fixture(name="db_url", params=["sqlite", "postgresql"])
def migration_db_url(request, tmp_path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'benchd.sqlite'}"
    return normalize_url(request.getfixturevalue("pg_url"))


def old_release_database(url: str) -> dict:
    """The previous release's database: its DDL as create_all emitted it, and one of each
    row (inserted through the reflected old tables, not through today's benchd.schema).
    Returns the rows inserted, by table."""
    engine = create_engine(url)
    ddl = (DATA / f"{engine.dialect.name}.sql").read_text()
    statements = [s.strip() for s in ddl.split(";")]
    rows = {
        "imus": {"id": 1, "serial": "SN-OLD", "model": "FOG-Q", "created_at": 1.0e9},
        "campaigns": {"id": 1, "imu_id": 1, "name": "old campaign",
                      "site": {"latitude_deg": 45.0}, "plates": {"level": {"roll_deg": 0}},
                      "initial_calibration": {"gyro": [1, 2, 3]}, "noise": {"arw": 0.01},
                      "sample_kind": "rate", "sample_rate_hz": 100.0,
                      "spec": {"name": "old campaign", "extra": "kept"},
                      "created_at": 1.0e9 + 1, "created_by": "api"},
        "datasets": {"id": 1, "campaign_id": 1, "plate": "level", "state": "complete",
                     "reason": "locked", "counts": {"gaps": 0}, "quality": {"rest_s": 5.0},
                     "sample_path": "samples/campaign1/ds0001.bsmp", "n_samples": 4321,
                     "checksum": "ab" * 32, "start_device_t": 1.5, "end_device_t": 60.25,
                     "created_at": 1.0e9 + 2, "updated_at": 1.0e9 + 3, "sealed_at": 1.0e9 + 3,
                     "created_by": "ann"},
        "transitions": {"id": 1, "dataset_id": 1, "seq": 1, "device_t": 60.25,
                        "host_t": 1.0e9 + 3, "from_state": "final_rest", "to_state": "complete",
                        "reason": "locked", "actor": "ann"},
        "solves": {"id": 1, "campaign_id": 1, "status": "done", "progress": 1.0,
                   "message": "done", "options": {"iterations": 3}, "inputs": [[1, "ab" * 32]],
                   "software_version": "0.1.0", "result": {"verdict": "ok"}, "error": None,
                   "created_at": 1.0e9 + 4, "started_at": 1.0e9 + 5, "finished_at": 1.0e9 + 6,
                   "created_by": "api"},
        "audit": {"id": 1, "at": 1.0e9 + 2, "actor": "ann", "action": "create_dataset",
                  "target": "dataset:1", "detail": {"plate": "level"}},
        "certificates": {"id": 1, "number": "CAL-2026-0001", "solve_id": 1, "campaign_id": 1,
                         "status": "issued", "valid": 1, "verdict": "ok", "reasons": [],
                         "supersedes_id": None, "superseded_by_id": None,
                         "created_at": 1.0e9 + 7, "created_by": "eve", "reviewed_at": 1.0e9 + 8,
                         "reviewed_by": "quinn", "issued_at": 1.0e9 + 9, "issued_by": "quinn",
                         "html": "<html>frozen</html>", "sha256": "cd" * 32},
    }
    with engine.begin() as conn:
        for s in statements:
            body = "\n".join(ln for ln in s.splitlines() if not ln.startswith("--")).strip()
            if body:
                conn.execute(text(body))
    old = MetaData()
    old.reflect(engine)
    with engine.begin() as conn:
        for name, row in rows.items():
            conn.execute(insert(old.tables[name]).values(**row))
        if engine.dialect.name == "postgresql":  # explicit ids: move the sequences on
            for name in rows:
                conn.execute(text(f"SELECT setval(pg_get_serial_sequence('{name}', 'id'), 1)"))
    engine.dispose()
    return rows
