"""`benchd db upgrade` / `benchd db current`: the schema revision of the bench database.

The database is the daemon's: the same ``--config``, ``BENCHD_*`` environment,
``--database-url`` and ``--data-dir`` as ``benchd serve``.  Back the database up first
(SQLite: copy the file while the daemon is stopped; PostgreSQL: ``pg_dump``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="db_command", metavar="ACTION")
    sub.required = True
    for name, help_ in (("upgrade", "migrate the database to this benchd's schema revision"),
                        ("current", "print the database's schema revision and the head")):
        q = sub.add_parser(name, help=help_, description=help_)
        q.add_argument("--config", type=Path, help="TOML settings file (as for benchd serve)")
        q.add_argument("--data-dir", dest="data_dir", type=Path,
                       help="data directory (./var; the SQLite file is under it)")
        q.add_argument("--database-url", dest="database_url",
                       help="SQLAlchemy URL (default sqlite under the data directory)")
        if name == "upgrade":
            q.add_argument("--bench-id", dest="bench_id",
                           help="the bench that recorded the existing rows, when a revision "
                           "adds bench ids (default: the settings' bench_id)")


def run(args: argparse.Namespace) -> int:
    from sqlalchemy import create_engine

    from benchd import dbmigrate
    from benchd.settings import load_settings
    from benchd.storage import normalize_url

    try:
        settings = load_settings(args.config, data_dir=args.data_dir,
                                 database_url=args.database_url,
                                 bench_id=getattr(args, "bench_id", None))
    except ValueError as err:
        print(f"benchd db: {err}", file=sys.stderr)
        return 2
    url = normalize_url(settings.resolved_database_url)
    if url.startswith("sqlite:///"):
        db = Path(url[len("sqlite:///"):])
        if args.db_command == "upgrade" and not db.exists():
            print(f"benchd db upgrade: {db}: no such database file (the daemon creates a new "
                  "one at the head revision by itself)", file=sys.stderr)
            return 2
    engine = create_engine(url)
    try:
        if args.db_command == "current":
            print(dbmigrate.describe(engine))
            return 0
        applied = dbmigrate.upgrade(engine, bench_id=settings.bench_id)
        where = engine.url.render_as_string(hide_password=True)
        if applied:
            print(f"{where}: applied {', '.join(applied)}; now at {dbmigrate.head()}")
        else:
            print(f"{where}: already at {dbmigrate.head()}; nothing to do")
        return 0
    except dbmigrate.SchemaError as err:
        print(f"benchd db: {err}", file=sys.stderr)
        return 1
    finally:
        engine.dispose()
