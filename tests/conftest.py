"""Shared fixtures: the real app (FastAPI lifespan entered, so the bench threads run) built
from settings under the test's ``tmp_path``.

``make_client(**settings)`` builds as many apps as a test needs (each closed at teardown);
``client`` is one app on the simulated bench at 100 Hz with :data:`TOKEN`.  Modules that
need their own device or token pass settings to ``make_client`` instead of declaring their
own ``create_app`` fixture.

``browser`` is Debian's Chromium through Playwright, one per test module (the page tests;
tests/helpers/browser.py has the rest of their kit and skips them when a need is missing).

Backends: the apps run on SQLite unless the test module lists more in a module-level
``BACKENDS`` tuple, e.g. ``BACKENDS = ("sqlite", "postgresql")``: each of its tests then runs
once per backend (the ``backend`` fixture; ``db_url`` is the test's database: None = SQLite
under ``tmp_path``, else a fresh database on the real PostgreSQL server of conftest_pg that
every app of the test shares, as they share the SQLite file).  Which modules do so, and why
those: docs/lab.md.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from conftest_pg import pg_server, pg_url  # noqa: F401  (fixtures, one server per session)
from fastapi.testclient import TestClient

from benchd.app import create_app
from benchd.settings import load_settings

# Starlette's TestClient sends ``Host: testserver``, which the daemon's DNS-rebinding guard
# (``allowed_hosts``, localhost names by default) refuses: the tests add it through the
# environment, as an operator adds the bench's host name.
os.environ.setdefault("BENCHD_ALLOWED_HOSTS",
                      json.dumps(["localhost", "127.0.0.1", "::1", "testserver"]))

TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}

MakeClient = Callable[..., TestClient]


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "backend" in metafunc.fixturenames:
        backends = getattr(metafunc.module, "BACKENDS", ("sqlite",))
        metafunc.parametrize("backend", backends, scope="function")


@pytest.fixture
def db_url(request: pytest.FixtureRequest, backend: str) -> str | None:
    """The test's database URL (None: SQLite under tmp_path) for its ``backend``."""
    if backend == "sqlite":
        return None
    if backend == "postgresql":
        return request.getfixturevalue("pg_url")
    raise ValueError(f"BACKENDS: unknown backend {backend!r} (sqlite, postgresql)")


@pytest.fixture
def make_client(tmp_path, db_url) -> Iterator[MakeClient]:
    """``make_client(**settings) -> TestClient``: the app with ``load_settings(None,
    data_dir=tmp_path, token=TOKEN, **settings)``, started; every one is closed at teardown
    (in reverse order)."""
    with contextlib.ExitStack() as stack:

        def make(**settings: Any) -> TestClient:
            settings.setdefault("data_dir", tmp_path)
            if db_url is not None:
                settings.setdefault("database_url", db_url)
            settings.setdefault("token", TOKEN)
            client = TestClient(create_app(load_settings(None, **settings)))
            return stack.enter_context(client)

        yield make


@pytest.fixture
def client(make_client: MakeClient) -> TestClient:
    """The app on the simulated bench (100 Hz), token :data:`TOKEN`."""
    return make_client(sim_rate_hz=100.0)


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    from helpers.browser import CHROME_ARGS, CHROMIUM, sync_api

    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROME_ARGS)
        yield b
        b.close()
