"""The database every store shares: URL, engine, SQLite pragmas and writer lock, one
transaction helper, and the check that the SQLite file is still the one opened.

URL: ``BENCHD_DATABASE_URL`` (or the ``url`` argument).  ``postgresql://`` and ``postgres://``
are normalized to the psycopg 3 driver (``postgresql+psycopg://``).  Without a URL the
database is ``<data_dir>/benchd.sqlite`` (WAL journal, synchronous=FULL, foreign keys on).
The engine pools connections, and SQLite writers in this process are serialized by a lock
(SQLite allows one writer at a time).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, CursorResult, create_engine, event
from sqlalchemy.engine import Engine, make_url

from benchd.stores.errors import DatabaseGone

SQLITE_NAME = "benchd.sqlite"  # the one default database file name (settings uses it too)
DEFAULT_BENCH_ID = "bench-1"  # a lone bench's id (settings and migration 0002 use it too)


def normalize_url(url: str) -> str:
    """Map ``postgres://`` / ``postgresql://`` to the psycopg 3 driver; leave others as they are."""
    for prefix in ("postgres://", "postgresql://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix) :]
    return url


def resolve_url(url: str | None = None, data_dir: str | os.PathLike[str] = "var") -> str:
    url = url or os.environ.get("BENCHD_DATABASE_URL") or None
    if url is None:
        path = Path(data_dir) / SQLITE_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        return f"sqlite:///{path}"
    return normalize_url(url)


def _sqlite_pragmas(busy_timeout_s: float) -> Callable[[Any, Any], None]:
    def on_connect(dbapi_conn: Any, _record: Any) -> None:
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=FULL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute(f"PRAGMA busy_timeout={int(busy_timeout_s * 1000)}")
        cur.close()

    return on_connect


def now_or(now: float | None) -> float:
    """``now`` (a test's fixed time) or the host clock (unix seconds)."""
    return time.time() if now is None else float(now)


def row_dict(r: Any) -> dict[str, Any]:
    return dict(r._mapping)


def new_id(res: CursorResult[Any]) -> int:
    """The id of the row an INSERT made."""
    pk = res.inserted_primary_key
    assert pk is not None, "an INSERT of one row"
    return int(pk[0])


class Database:
    """One engine, its transactions, and who this daemon is (``bench_id``)."""

    def __init__(
        self, url: str | None = None, data_dir: str | os.PathLike[str] = "var", echo: bool = False,
        busy_timeout_s: float = 30.0, bench_id: str = DEFAULT_BENCH_ID,
    ) -> None:
        self.bench_id = bench_id
        self.url = resolve_url(url, data_dir)
        # Sample paths are stored relative to it (resolved once, at start-up).
        self.data_dir = Path(data_dir).resolve()
        u = make_url(self.url)
        self.dialect = u.get_backend_name()
        kwargs: dict[str, Any] = {"echo": echo, "future": True}
        if self.dialect == "sqlite":
            # How long a write waits for a lock held by another process (SQLite busy timeout).
            kwargs["connect_args"] = {"check_same_thread": False, "timeout": busy_timeout_s}
        else:
            kwargs["pool_pre_ping"] = True
        self.engine: Engine = create_engine(self.url, **kwargs)
        if self.dialect == "sqlite":
            event.listen(self.engine, "connect", _sqlite_pragmas(busy_timeout_s))
        # SQLite has one writer at a time; serializing in-process avoids "database is locked".
        self._wlock: threading.RLock | None = (
            threading.RLock() if self.dialect == "sqlite" else None
        )
        # An empty database gets the schema; one behind the migrations is refused (naming
        # `benchd db upgrade`), as is one migrated by a newer benchd (benchd.dbmigrate).
        from benchd.dbmigrate import check_schema

        try:
            self.schema_action = check_schema(self.engine)
        except BaseException:
            self.engine.dispose()
            raise
        self._db_file = self._sqlite_file()
        self._db_identity = self._identity()

    def close(self) -> None:
        self.engine.dispose()

    # -- the database file itself ---------------------------------------------------------

    def _sqlite_file(self) -> Path | None:
        if self.dialect != "sqlite":
            return None
        db = make_url(self.url).database
        return Path(db).resolve() if db and db != ":memory:" else None

    def _identity(self) -> tuple[int, int] | None:
        if self._db_file is None:
            return None
        try:
            st = os.stat(self._db_file)
        except FileNotFoundError:
            return None
        return (st.st_dev, st.st_ino)

    def database_problem(self) -> str:
        """Why the database cannot be trusted now ("" when it can): the SQLite file was
        deleted or replaced after start-up (this process's connections would keep writing
        to the deleted inode, and everything would vanish at restart)."""
        if self._db_file is None:
            return ""
        now = self._identity()
        if now is None:
            return (f"the database file {self._db_file} was deleted while the daemon ran; "
                    "writes are refused; restore it or restart the daemon")
        if now != self._db_identity:
            return (f"the database file {self._db_file} was replaced while the daemon ran; "
                    "writes are refused; restart the daemon")
        return ""

    @contextmanager
    def tx(self) -> Iterator[Connection]:
        """One write transaction (refused with DatabaseGone when the file was replaced)."""
        problem = self.database_problem()
        if problem:
            raise DatabaseGone(problem)
        if self._wlock is None:
            with self.engine.begin() as conn:
                yield conn
        else:
            with self._wlock, self.engine.begin() as conn:
                yield conn

    def read(self) -> Connection:
        """A connection for reading (``with db.read() as conn``)."""
        return self.engine.connect()
