"""`benchd token add|list|revoke`: people's API tokens, on the bench database directly.

    benchd token add NAME --role R[,R2] [--config F | --database-url URL | --data-dir DIR]
    benchd token list [...]
    benchd token revoke ID [...]

Roles: technician, engineer, quality_manager, admin (benchd/roles.py).  ``add`` prints the
token once (only its argon2 hash is stored).  The first token added ends the single-token
mode: from then on the shared token of `benchd serve` is refused and every request names
its person.  The database is the daemon's (same settings as `benchd serve`); the audit
trail records these commands as ``<login>@cli``.
"""

from __future__ import annotations

import argparse
import getpass
import sys
from pathlib import Path


def _db_options(q: argparse.ArgumentParser) -> None:
    q.add_argument("--config", type=Path, help="TOML settings file (as for benchd serve)")
    q.add_argument("--data-dir", dest="data_dir", type=Path,
                   help="data directory (./var; the SQLite file is under it)")
    q.add_argument("--database-url", dest="database_url",
                   help="SQLAlchemy URL (default sqlite under the data directory)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="token_command", metavar="ACTION")
    sub.required = True
    q = sub.add_parser("add", help="add a person's token (printed once)")
    q.add_argument("name", metavar="NAME", help="the person, as the audit trail names them")
    q.add_argument("--role", required=True, action="append", metavar="R",
                   help="technician, engineer, quality_manager or admin (repeat or comma)")
    _db_options(q)
    q = sub.add_parser("list", help="list tokens (never the tokens themselves)")
    _db_options(q)
    q = sub.add_parser("revoke", help="revoke a token by its id")
    q.add_argument("id", type=int, metavar="ID", help="token id (from `benchd token list`)")
    _db_options(q)


def _actor() -> str:
    try:
        return f"{getpass.getuser()}@cli"
    except (KeyError, OSError):
        return "cli"


def run(args: argparse.Namespace) -> int:
    from benchd.dbmigrate import SchemaError
    from benchd.settings import load_settings
    from benchd.storage import InvalidInput, NotFound, StateConflict, Storage
    from benchd.tokens_store import TokenStore

    try:
        settings = load_settings(args.config, data_dir=args.data_dir,
                                 database_url=args.database_url)
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        storage = Storage(settings.resolved_database_url, data_dir=settings.data_dir,
                          busy_timeout_s=settings.db_busy_timeout_s)
    except (ValueError, SchemaError) as err:
        print(f"benchd token: {err}", file=sys.stderr)
        return 2
    try:
        ts = TokenStore(storage)
        if args.token_command == "add":
            roles = ",".join(args.role)
            row, token = ts.add(args.name, roles, _actor())
            print(f"token {row['id']} for {row['name']} ({', '.join(row['roles'])}):")
            print(token)
            print("(shown this once; only its argon2 hash is stored)", file=sys.stderr)
        elif args.token_command == "list":
            print(f"{'id':>4}  {'name':24s} {'roles':40s} state")
            for r in ts.list():
                state = "active" if r["active"] else f"revoked by {r['revoked_by']}"
                print(f"{r['id']:>4}  {r['name']:24s} {', '.join(r['roles']):40s} {state}")
        else:
            row = ts.revoke(args.id, _actor())
            print(f"token {row['id']} of {row['name']} revoked")
        return 0
    except (InvalidInput, NotFound, StateConflict) as err:
        print(f"benchd token {args.token_command}: {err}", file=sys.stderr)
        return 2
    finally:
        storage.close()
