"""`benchd worker`: run the lab's solves from the PostgreSQL queue (benchd/solve_queue.py) on
this host, until SIGTERM/SIGINT (a solve in progress is handed back to the queue at once;
after SIGKILL another worker retries it once its lease expires).

The database is the daemons': the same ``--config`` / ``BENCHD_DATABASE_URL``.  The sample
files of a solve are read at the paths the bench stored (the lab's share mounted at the same
path on every host: deploy/README.md); each is re-checked against its sha256.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="TOML settings file (as for benchd serve)")
    p.add_argument("--database-url", dest="database_url",
                   help="PostgreSQL URL of the lab (default: the settings' database_url)")
    p.add_argument("--name", help="this worker's name in the queue (default host:pid)")
    p.add_argument("--lease-s", dest="lease_s", type=float,
                   help="lease on a running solve [s] (default: the settings' solve_lease_s)")
    p.add_argument("--poll-s", dest="poll_s", type=float, default=1.0,
                   help="how often an idle worker looks for queued solves [s] (default 1)")


def run(args: argparse.Namespace) -> int:
    from benchd.dbmigrate import SchemaError
    from benchd.settings import load_settings
    from benchd.solve_queue import SolveQueue, Worker
    from benchd.storage import Storage

    try:
        settings = load_settings(args.config, database_url=args.database_url)
    except ValueError as err:
        print(f"benchd worker: {err}", file=sys.stderr)
        return 2
    if not settings.database_url or not settings.database_url.startswith(("postgres",)):
        print("benchd worker: needs the lab's PostgreSQL database (--database-url or "
              "BENCHD_DATABASE_URL=postgresql://...); with SQLite the daemon runs its own "
              "solves", file=sys.stderr)
        return 2
    try:
        storage = Storage(settings.database_url, data_dir=settings.data_dir,
                          bench_id=settings.bench_id)
    except SchemaError as err:
        print(f"benchd worker: {err}", file=sys.stderr)
        return 1
    queue = SolveQueue(storage, args.name, args.lease_s or settings.solve_lease_s)
    worker = Worker(queue, poll_s=args.poll_s, log=lambda m: print(f"benchd worker: {m}",
                                                                   flush=True))
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: worker.stop())
    print(f"benchd worker {queue.owner}: waiting for solves (lease {queue.lease_s:g} s)",
          flush=True)
    try:
        worker.run()
    finally:
        storage.close()
    return 0
