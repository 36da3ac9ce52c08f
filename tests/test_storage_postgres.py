"""Storage on a REAL PostgreSQL server only (see conftest_pg): the database URL from the
environment, sample paths shared by benches.  The storage tests that run on both backends are
in test_storage.py."""

from __future__ import annotations

from helpers.storage_inputs import spec

from benchd.storage import Storage


def test_postgres_url_from_environment(monkeypatch, pg_url):
    monkeypatch.setenv("BENCHD_DATABASE_URL", pg_url)
    s = Storage()
    try:
        with s.engine.connect() as conn:
            assert conn.exec_driver_sql("select version()").scalar().startswith("PostgreSQL")
        assert s.list_campaigns() == []
    finally:
        s.close()


def test_sample_paths_are_absolute_on_a_shared_database(pg_url, tmp_path):
    """Each bench has its own data directory: on PostgreSQL a sample path is stored absolute,
    so another bench's daemon (or a worker) resolves it to the same file."""
    b1 = Storage(pg_url, data_dir=tmp_path / "bench-1", bench_id="bench-1")
    b2 = Storage(pg_url, data_dir=tmp_path / "bench-2", bench_id="bench-2")
    try:
        c = b1.create_campaign(spec())
        d = b1.create_dataset(c.id, "level")
        f = tmp_path / "bench-1" / "samples" / "campaign1" / "ds0001.bsmp"
        f.parent.mkdir(parents=True)
        f.write_bytes(b"x")
        b1.set_sample_path(d.id, str(f))
        with b1.engine.connect() as conn:
            stored = conn.exec_driver_sql(
                f"SELECT sample_path FROM datasets WHERE id = {d.id}").scalar_one()
        assert stored == str(f.resolve())
        assert b2.get_dataset(d.id).sample_path == str(f.resolve())
        assert b2.normalize_sample_paths() == 0 and b1.normalize_sample_paths() == 0
    finally:
        b1.close()
        b2.close()
