"""Migration 0100_people_tokens on SQLite and a real PostgreSQL server: a database at the
revision before it, with rows, upgrades in place (rows intact), gains an empty ``tokens``
table (so the bench stays in single-token mode) and takes people's tokens after."""

from __future__ import annotations

from helpers.old_release_db import (  # noqa: F401  (migration_db_url: the db_url fixture)
    migration_db_url,
    old_release_database,
)
from sqlalchemy import create_engine, inspect, select

from benchd import dbmigrate
from benchd import schema as S
from benchd.storage import Storage
from benchd.tokens_store import TokenStore

REVISION = "0100_people_tokens"


def test_people_tokens_revision_upgrades_a_database_of_the_previous_revision(
        db_url, tmp_path) -> None:
    down = dbmigrate.script().get_revision(REVISION).down_revision
    assert isinstance(down, str)
    rows = old_release_database(db_url)
    engine = create_engine(db_url)
    try:
        dbmigrate.upgrade(engine, revision=down)  # the schema just before this revision
        with engine.connect() as conn:
            assert dbmigrate.current(conn) == down
            assert "tokens" not in inspect(conn).get_table_names()
        applied = dbmigrate.upgrade(engine)
        assert REVISION in applied
        with engine.connect() as conn:
            assert dbmigrate.current(conn) == dbmigrate.head()
            assert conn.execute(select(S.tokens)).all() == []
            for name, row in rows.items():
                t = S.metadata.tables[name]
                got = conn.execute(select(t).where(t.c.id == 1)).one()._mapping
                for k, v in row.items():
                    assert got[k] == v, f"{name}.{k} changed by the upgrade"
    finally:
        engine.dispose()
    st = Storage(db_url, data_dir=tmp_path)
    try:
        ts = TokenStore(st)
        assert not ts.any_active()
        row, tok = ts.add("quinn", ["quality_manager"], "setup@cli")
        assert ts.verify(tok).roles == ("quality_manager",) and ts.any_active()
        assert st.list_audit(limit=1)[0].action == "add_token"
    finally:
        st.close()
