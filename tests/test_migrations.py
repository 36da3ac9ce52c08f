"""Schema migrations (benchd/dbmigrate.py, benchd/migrations): one head; the migration
scripts build the same schema as benchd.schema's create_all; a database made by the previous
release's schema (tests/data/schema_v0/*.sql, the DDL of release 0.1.0 frozen) with rows in
it is refused by the daemon, upgrades in place with ``benchd db upgrade`` and keeps its
rows, on SQLite and on a real PostgreSQL server (conftest_pg)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from helpers.old_release_db import (  # noqa: F401  (migration_db_url: the db_url fixture)
    migration_db_url,
    old_release_database,
)
from sqlalchemy import create_engine, select, text

from benchd import dbmigrate
from benchd import schema as S
from benchd.cli import main as cli_main
from benchd.storage import Storage

REPO = Path(__file__).resolve().parent.parent


def test_one_head_and_a_linear_history() -> None:
    sc = dbmigrate.script()
    assert len(sc.get_heads()) == 1, (
        f"several heads {sc.get_heads()}: two revisions share a down_revision; relink the "
        "later one onto the other")
    revs = list(sc.walk_revisions())
    assert revs[-1].revision == "0001" and revs[-1].down_revision is None
    downs = [r.down_revision for r in revs]
    assert len(set(downs)) == len(downs), "a revision is the parent of two others"
    assert dbmigrate.head() == revs[0].revision


def test_migrations_build_the_schema_of_benchd_schema(db_url) -> None:
    """Upgrading an empty database through every revision gives exactly the tables,
    columns, types, nullability and indexes that create_all builds (the daemon creates a
    fresh database with create_all + stamp)."""
    engine = create_engine(db_url)
    try:
        with engine.begin() as conn:
            command.upgrade(dbmigrate.alembic_config(connection=conn), "head")
        with engine.connect() as conn:
            mc = MigrationContext.configure(conn, opts={"compare_type": True})
            diff = compare_metadata(mc, S.metadata)
            assert diff == [], diff
            assert dbmigrate.state(conn) == ("current", dbmigrate.head())
    finally:
        engine.dispose()


def test_fresh_database_is_created_at_the_head(db_url, tmp_path) -> None:
    st = Storage(db_url, data_dir=tmp_path)
    try:
        assert st.schema_action == "created"
        with st.engine.connect() as conn:
            assert dbmigrate.current(conn) == dbmigrate.head()
    finally:
        st.close()
    st = Storage(db_url, data_dir=tmp_path)
    assert st.schema_action == "current"
    st.close()


def test_previous_release_database_upgrades_in_place(db_url, tmp_path, capsys) -> None:
    rows = old_release_database(db_url)
    with pytest.raises(dbmigrate.SchemaBehind, match="benchd db upgrade"):
        Storage(db_url, data_dir=tmp_path)
    assert cli_main(["db", "current", "--database-url", db_url]) == 0
    assert "release 0.1.0" in capsys.readouterr().out
    assert cli_main(["db", "upgrade", "--database-url", db_url, "--data-dir",
                     str(tmp_path), "--bench-id", "bench-7"]) == 0
    out = capsys.readouterr().out
    assert f"now at {dbmigrate.head()}" in out and "0001" in out
    st = Storage(db_url, data_dir=tmp_path, bench_id="bench-7")
    try:
        assert st.schema_action == "current"
        with st.engine.connect() as conn:
            for name, row in rows.items():
                got = conn.execute(select(S.metadata.tables[name])
                                   .where(S.metadata.tables[name].c.id == 1)).one()._mapping
                for k, v in row.items():
                    assert got[k] == v, f"{name}.{k}: {got[k]!r} != {v!r} after the upgrade"
                if "bench_id" in got:  # the bench that recorded them, as the upgrade was told
                    assert got["bench_id"] == "bench-7", name
        # ... and the store works on them: the next ids follow the old rows.
        camp = st.get_campaign(1)
        assert camp.imu_serial == "SN-OLD" and camp.dataset_states == {"complete": 1}
        assert st.get_dataset(1).transitions[0].to_state == "complete"
        assert st.get_solve(1).result == {"verdict": "ok"}
        ds = st.create_dataset(1, "level", actor="ann")
        assert ds.id == 2 and ds.bench_id == "bench-7"
        st.update_dataset_state(1, "complete", reason="locked")  # its own, after the upgrade
    finally:
        st.close()
    # Once more is a no-op.
    assert cli_main(["db", "upgrade", "--database-url", db_url]) == 0
    assert "nothing to do" in capsys.readouterr().out


def test_database_of_a_newer_benchd_is_refused(db_url, tmp_path) -> None:
    Storage(db_url, data_dir=tmp_path).close()
    engine = create_engine(db_url)
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = 'f00dfeed'"))
    engine.dispose()
    with pytest.raises(dbmigrate.SchemaAhead, match="newer benchd"):
        Storage(db_url, data_dir=tmp_path)


def test_serve_refuses_a_database_behind_and_names_the_command(tmp_path) -> None:
    db = tmp_path / "benchd.sqlite"
    old_release_database(f"sqlite:///{db}")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run(
        [sys.executable, "-m", "benchd.cli", "serve", "--data-dir", str(tmp_path), "--port",
         "0"], capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert res.returncode == 1, res.stderr
    assert "`benchd db upgrade`" in res.stderr and "release 0.1.0" in res.stderr
    assert "Traceback" not in res.stderr
