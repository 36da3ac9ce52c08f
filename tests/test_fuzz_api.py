"""Fuzz the REST API from its own OpenAPI schema (schemathesis, in-process ASGI): no input may
give a 5xx, and every 4xx carries a ``detail``.  Requests go with the token, so the fuzzer
reaches the handlers behind the auth check (test_security covers the tokenless side)."""

from __future__ import annotations

import tempfile

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings

from benchd.app import create_app
from benchd.settings import load_settings

TOKEN = "fuzz-token-0123456789"
_DIR = tempfile.mkdtemp(prefix="benchd-fuzz-")
APP = create_app(load_settings(None, data_dir=_DIR, token=TOKEN, sim_speed=5.0,
                               sim_rate_hz=100.0))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module", autouse=True)
def running_daemon():
    with TestClient(APP) as c:  # runs the lifespan: storage, bench, jobs on app.state
        yield c


# The live stream never ends by itself; it is exercised in test_api_flow/test_events.
@schema.exclude(path="/api/events").parametrize()
@settings(max_examples=25, deadline=None,
          suppress_health_check=list(HealthCheck))
def test_no_5xx_and_a_detail_on_every_4xx(case):
    case.headers = {**(case.headers or {}), "Authorization": f"Bearer {TOKEN}"}
    r = case.call()
    assert r.status_code < 500, (case.method, case.path, r.status_code, r.text[:300])
    if 400 <= r.status_code < 500:
        body = r.json()
        assert isinstance(body, dict) and body.get("detail"), (r.status_code, r.text[:300])
