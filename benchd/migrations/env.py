"""Alembic environment of benchd: run by :mod:`benchd.dbmigrate` (``benchd db upgrade``).

The connection comes from ``config.attributes["connection"]`` when the caller has one open,
else from the ``sqlalchemy.url`` option.  The migration engine is a plain one: SQLite's
foreign keys stay off while tables are rebuilt (batch mode), as SQLite's ALTER TABLE needs.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection, create_engine

from benchd import schema as S

config = context.config
target_metadata = S.metadata


def _run(connection: Connection) -> None:
    context.configure(
        connection=connection, target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",
        # One transaction per migration: a failed step leaves the previous revision intact
        # (PostgreSQL's DDL is transactional; SQLite's mostly is).
        transaction_per_migration=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    conn = config.attributes.get("connection")
    if conn is not None:
        _run(conn)
        return
    url = config.get_main_option("sqlalchemy.url")
    assert url is not None, "benchd.dbmigrate sets sqlalchemy.url"
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            _run(connection)
            connection.commit()
    finally:
        engine.dispose()


if context.is_offline_mode():
    context.configure(url=config.get_main_option("sqlalchemy.url"),
                      target_metadata=target_metadata, literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()
else:
    run_migrations_online()
