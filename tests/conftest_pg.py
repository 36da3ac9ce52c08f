"""Pytest fixtures that run a REAL PostgreSQL server for the storage tests.

``pg_server`` (session): ``initdb`` + ``pg_ctl start`` into a temporary directory, listening on
127.0.0.1 on a free port, trust authentication, torn down (``pg_ctl stop``, directory
removed) at the end of the session.  PostgreSQL refuses to run as root, so when the tests
run as root the server runs as the ``postgres`` system user (``runuser -u postgres``).
``pg_url`` (function): a fresh, empty database on that server for each test.

If the server binaries are absent the fixtures FAIL (not skip) with a message saying where
they were looked for: ``make test`` is expected to install them.

Use from a test module: ``from conftest_pg import pg_server, pg_url  # noqa: F401``.
"""

from __future__ import annotations

import glob
import itertools
import os
import pwd
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from helpers.ports import free_port

SEARCH = ["/usr/local/bin", *sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True)]
PG_USER = "postgres"  # the system account used when the tests run as root
DB_USER = "bench"


def find_bin(name: str) -> str | None:
    for d in SEARCH:
        p = Path(d) / name
        if p.is_file() and os.access(p, os.X_OK):
            return str(p)
    return shutil.which(name)


@dataclass(frozen=True)
class PgServer:
    host: str
    port: int
    user: str
    datadir: Path

    def url(self, dbname: str = "postgres") -> str:
        return f"postgresql://{self.user}@{self.host}:{self.port}/{dbname}"


def _run(cmd: list[str], as_user: str | None, what: str) -> None:
    if as_user is not None:
        cmd = ["runuser", "-u", as_user, "--", *cmd]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if res.returncode != 0:
        pytest.fail(f"PostgreSQL test server: {what} failed ({' '.join(cmd)}):\n"
                    f"{res.stdout}\n{res.stderr}", pytrace=False)


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PgServer]:
    initdb, pg_ctl = find_bin("initdb"), find_bin("pg_ctl")
    if not (initdb and pg_ctl):
        pytest.fail(
            "PostgreSQL server binaries not found: need initdb and pg_ctl in "
            f"{SEARCH} or on PATH (install the postgresql server package; `make test` does)",
            pytrace=False,
        )
    as_user: str | None = None
    root = Path(tempfile.mkdtemp(prefix="benchd-pg-"))
    if os.geteuid() == 0:
        try:
            pw = pwd.getpwnam(PG_USER)
        except KeyError:
            shutil.rmtree(root, ignore_errors=True)
            pytest.fail(f"running as root and there is no {PG_USER!r} system user to run the "
                        "PostgreSQL test server (initdb refuses root)", pytrace=False)
        if shutil.which("runuser") is None:
            pytest.fail("running as root but `runuser` is missing; cannot start PostgreSQL",
                        pytrace=False)
        os.chown(root, pw.pw_uid, pw.pw_gid)
        as_user = PG_USER
    datadir, sockdir, log = root / "data", root, root / "server.log"
    port = free_port()
    started = False
    try:
        _run([initdb, "-D", str(datadir), "-U", DB_USER, "--auth=trust", "-E", "UTF8",
              "--no-sync", "--no-instructions"], as_user, "initdb")
        opts = (f"-p {port} -k {sockdir} -c listen_addresses=127.0.0.1 -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off")
        _run([pg_ctl, "-D", str(datadir), "-l", str(log), "-o", opts, "-w", "-t", "60", "start"],
             as_user, "pg_ctl start")
        started = True
        yield PgServer("127.0.0.1", port, DB_USER, datadir)
    finally:
        if started:
            cmd = [pg_ctl, "-D", str(datadir), "-m", "fast", "-w", "stop"]
            if as_user is not None:
                cmd = ["runuser", "-u", as_user, "--", *cmd]
            subprocess.run(cmd, capture_output=True, timeout=60)
        shutil.rmtree(root, ignore_errors=True)


_counter = itertools.count(1)


@pytest.fixture
def pg_url(pg_server: PgServer) -> Iterator[str]:
    """A fresh empty database for one test (dropped afterwards)."""
    import psycopg

    name = f"benchd_test_{os.getpid()}_{next(_counter)}"
    admin = f"host={pg_server.host} port={pg_server.port} user={pg_server.user} dbname=postgres"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    yield pg_server.url(name)
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
