"""The storage tests of test_storage.py against a REAL PostgreSQL server (see conftest_pg)."""

from __future__ import annotations

import pytest
from test_storage import (  # noqa: F401  (collected again here with the PostgreSQL store)
    test_benches_sharing_a_database_own_their_datasets,
    test_campaign_bad_fields_are_named,
    test_campaign_create_list_get,
    test_concurrent_threads,
    test_dataset_bad_inputs_change_nothing,
    test_dataset_lifecycle_transitions_and_audit,
    test_recover_after_crash,
    test_solves,
    test_verify_sealed_detects_corruption,
)

from benchd.storage import Storage


@pytest.fixture
def store(pg_url):
    s = Storage(url=pg_url)
    assert s.dialect == "postgresql" and s.url.startswith("postgresql+psycopg://")
    yield s
    s.close()


def test_postgres_url_from_environment(monkeypatch, pg_url):
    monkeypatch.setenv("BENCHD_DATABASE_URL", pg_url)
    s = Storage()
    try:
        with s.engine.connect() as conn:
            assert conn.exec_driver_sql("select version()").scalar().startswith("PostgreSQL")
        assert s.list_campaigns() == []
    finally:
        s.close()
