"""Schema migrations of the bench database (Alembic; scripts in benchd/migrations/versions).

Three cases at daemon start (:func:`check_schema`, called by :class:`benchd.storage.Storage`):

* an **empty** database gets today's schema (``create_all``, one transaction) stamped at the
  head revision: a fresh bench needs no command.  ``tests/test_migrations.py`` checks that
  ``create_all`` and the migration scripts build the same schema, on SQLite and PostgreSQL.
* a database **at the head** revision opens.
* a database **behind** (an older revision, or a database of release 0.1.0 which has the
  tables but no ``alembic_version``) is refused with :class:`SchemaBehind`, whose message
  names ``benchd db upgrade``; a database **ahead** (a revision this benchd does not know,
  written by a newer release) is refused with :class:`SchemaAhead`.

``benchd db upgrade`` runs :func:`upgrade` (every revision from the stored one to the head,
each in its own transaction); ``benchd db current`` prints the stored and the head revision.
On PostgreSQL creation and upgrade hold an advisory lock, so several daemons or a daemon
and ``benchd db upgrade`` starting together do not race.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, Engine, inspect, text

from benchd import schema as S
from benchd.errors import BenchdError

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
UPGRADE_COMMAND = "benchd db upgrade"
# pg_advisory_xact_lock key of schema creation/upgrade ("bnch").
_PG_LOCK = 0x626E6368


class SchemaError(BenchdError):
    """The database's schema does not match this benchd."""


class SchemaBehind(SchemaError):
    """The database is at an older revision; ``benchd db upgrade`` brings it to the head."""


class SchemaAhead(SchemaError):
    """The database was migrated by a newer benchd."""


def alembic_config(url: str | None = None, **attributes: Any) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    if url is not None:
        cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    cfg.attributes.update(attributes)
    return cfg


@lru_cache(maxsize=1)
def script() -> ScriptDirectory:
    """The migration scripts (read once per process)."""
    return ScriptDirectory.from_config(alembic_config())


def head() -> str:
    """The head revision of this benchd (one head: tests/test_migrations.py checks it)."""
    heads = script().get_heads()
    if len(heads) != 1:
        raise SchemaError(f"benchd/migrations has {len(heads)} heads {heads}; expected one "
                          "(two revisions share a down_revision: relink the later one)")
    return heads[0]


def current(conn: Connection) -> str | None:
    """The stored revision, or None (no alembic_version: empty or release 0.1.0)."""
    heads = MigrationContext.configure(conn).get_current_heads()
    if len(heads) > 1:
        raise SchemaError(f"the database has several revisions {list(heads)}")
    return heads[0] if heads else None


def state(conn: Connection) -> tuple[str, str | None]:
    """``(status, revision)``: status is ``empty``, ``unversioned`` (tables of release 0.1.0
    without alembic_version), ``current``, ``behind`` or ``ahead``."""
    rev = current(conn)
    if rev is None:
        ours = set(S.metadata.tables) & set(inspect(conn).get_table_names())
        return ("unversioned" if ours else "empty"), None
    if rev == head():
        return "current", rev
    known = {s.revision for s in script().walk_revisions()}
    return ("behind" if rev in known else "ahead"), rev


@contextmanager
def _locked(engine: Engine) -> Iterator[Connection]:
    """One transaction; on PostgreSQL serialized against other benchd processes."""
    with engine.begin() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_LOCK})
        yield conn


def describe(engine: Engine) -> str:
    with engine.connect() as conn:
        st, rev = state(conn)
    where = engine.url.render_as_string(hide_password=True)
    if st == "empty":
        return f"{where}: empty database (the daemon creates the schema at revision {head()})"
    if st == "unversioned":
        return (f"{where}: schema of release 0.1.0 without a revision (behind the head "
                f"{head()}); run `{UPGRADE_COMMAND}`")
    return f"{where}: revision {rev} ({st}; head {head()})"


def check_schema(engine: Engine) -> str:
    """Create the schema in an empty database, accept one at the head, refuse others.
    Returns what was done: ``created`` or ``current``."""
    with _locked(engine) as conn:
        st, rev = state(conn)
        if st == "empty":
            S.metadata.create_all(conn)
            MigrationContext.configure(conn).stamp(script(), "head")
            return "created"
    where = engine.url.render_as_string(hide_password=True)
    if st == "current":
        return "current"
    if st == "ahead":
        raise SchemaAhead(
            f"database {where} is at revision {rev}, which this benchd (head {head()}) does "
            "not know: it was migrated by a newer benchd; run that release")
    was = "release 0.1.0 (no revision)" if rev is None else f"revision {rev}"
    raise SchemaBehind(
        f"database {where} has the schema of {was}, behind this benchd's revision {head()}; "
        f"back it up, then run `{UPGRADE_COMMAND}` (with the same --config or "
        "--database-url as the daemon) and start again")


def upgrade(engine: Engine, bench_id: str | None = None, revision: str = "head") -> list[str]:
    """Migrate to ``revision``; returns the revisions applied, oldest first.  ``bench_id``
    is given to migrations that fill a new column of existing rows (the bench that recorded
    them)."""
    with engine.connect() as conn:
        before = current(conn)
    with _locked(engine) as conn:
        cfg = alembic_config(connection=conn, bench_id=bench_id)
        command.upgrade(cfg, revision)
    with engine.connect() as conn:
        after = current(conn)
    sc = script()
    applied = []
    rev = after
    while rev is not None and rev != before:
        applied.append(rev)
        down = sc.get_revision(rev).down_revision
        rev = down if isinstance(down, str) or down is None else down[0]
    return applied[::-1]
