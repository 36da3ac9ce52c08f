"""Fuzz the REST API from its own OpenAPI schema (schemathesis, in-process ASGI): no input may
give a 5xx, and every 4xx carries a ``detail``.  Requests go with the token, so the fuzzer
reaches the handlers behind the auth check (test_security covers the tokenless side).

Stateful: valid resources are seeded first (an imported campaign with complete datasets, a
campaign recorded on the bench, a done solve, a draft certificate), and three cases in four
point their path ids at those resources (and, for the campaign and dataset bodies, keep
the fuzzer's extra keys on a valid body), so every mutating route is exercised on its 2xx
paths too; ``test_every_mutating_route_reached_2xx`` checks that it was."""

from __future__ import annotations

import itertools
import tempfile
from collections import defaultdict

import pytest
import schemathesis
from fastapi.testclient import TestClient
from helpers.documents import result_doc
from helpers.files import small_campaign_zip
from hypothesis import HealthCheck, settings

from benchd.app import create_app
from benchd.settings import load_settings
from benchd.tokens_store import TokenStore
from drivers.sim.imu import SimulatedImu

TOKEN = "fuzz-token-0123456789"
_DIR = tempfile.mkdtemp(prefix="benchd-fuzz-")
APP = create_app(load_settings(None, data_dir=_DIR, token=TOKEN, sim_speed=5.0,
                               sim_rate_hz=100.0))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SPEC = SimulatedImu(rate_hz=100.0).campaign_fields(100.0)
SEED: dict[str, list[int]] = {}
ZIP: list[bytes] = []
STATUS: dict[tuple[str, str], list[int]] = defaultdict(list)
_turn = itertools.count()


@pytest.fixture(scope="module", autouse=True)
def running_daemon():
    # One lifespan (storage, bench, jobs on app.state): the one schemathesis keeps for the
    # app while it calls it; started here first so that the seeds live in it.
    from schemathesis.python import asgi

    asgi._start_lifespan(APP)  # noqa: SLF001 - the same call its ASGI transport makes
    c = running_client()
    if True:
        ZIP.append(small_campaign_zip(2))
        imp = c.post("/api/campaigns/import", headers=AUTH,
                     files={"file": ("c.zip", ZIP[0], "application/zip")})
        assert imp.status_code == 201, imp.text
        rec = c.post("/api/campaigns", headers=AUTH, json=SPEC)
        assert rec.status_code == 201, rec.text
        # A done solve of the recorded campaign, its result as the worker stores it.
        st = c.app.state.storage
        sid = st.create_solve(rec.json()["id"], options={"mode": "gauss-newton"}, inputs=[],
                              software_version="t").id
        st.update_solve(sid, status="done", result=result_doc(), finished_at=1.7e9)
        cert = c.post(f"/api/solves/{sid}/certificates", headers=AUTH)
        assert cert.status_code == 201, cert.text
        SEED.update(campaign_id=[imp.json()["id"], rec.json()["id"]],
                    dataset_id=[d["id"] for d in imp.json()["datasets"]],
                    solve_id=[sid], cert_id=[cert.json()["id"]],
                    imported=[imp.json()["id"]], recording=[rec.json()["id"]])
        yield c


def _steer(case) -> None:
    """Three cases in four: path ids of seeded resources, and valid bodies that keep the
    fuzzer's extra keys (the fourth stays as generated)."""
    from schemathesis.python import asgi

    # schemathesis ends the app's lifespan after each operation's test and starts it again
    # at the next call: start it now, so that the seeding calls below reach a live app.
    asgi._start_lifespan(APP)  # noqa: SLF001
    turn = next(_turn)
    if turn % 4 == 3:
        return
    path, method = case.operation.path, case.method.upper()
    bench = APP.state.bench
    params = dict(case.path_parameters or {})
    for name in params:
        ids = SEED.get(name)
        if ids:
            params[name] = ids[turn % len(ids)]
    if path == "/api/campaigns/{campaign_id}/datasets":
        params["campaign_id"] = SEED["recording"][0]
        a = bench.active_dataset_id
        if a is not None:  # one dataset at a time on a bench: abort the previous one
            bench.action(a, "abort", "fuzz")
        case.body = {"plate": "level"}
    elif path == "/api/datasets/{dataset_id}/actions":
        a = bench.active_dataset_id
        if a is None:  # a dataset to act on: armed just now on the recorded campaign
            r = running_client().post(f"/api/campaigns/{SEED['recording'][0]}/datasets",
                                      headers=AUTH, json={"plate": "level"})
            a = r.json().get("id") if r.status_code == 201 else None
        if a is not None:
            params["dataset_id"] = a
    elif path == "/api/campaigns/{campaign_id}/solves":
        params["campaign_id"] = SEED["imported"][0]
    elif path == "/api/solves/{solve_id}/cancel":
        # A queued solve to cancel: submitted just now (the worker is busy or idle).
        r = running_client().post(f"/api/campaigns/{SEED['imported'][0]}/solves",
                                  headers=AUTH, json={})
        if r.status_code == 202:
            params["solve_id"] = r.json()["id"]
    elif path == "/api/campaigns" and method == "POST":
        extra = case.body if isinstance(case.body, dict) else {}
        case.body = {**SPEC, **{k: v for k, v in extra.items() if k not in SPEC}}
    elif path == "/api/campaigns/import":
        case.body = {"file": ZIP[0]}
    elif path.startswith("/api/certificates/{cert_id}/"):
        # review, then issue, each on a fresh draft of the done solve
        r = running_client().post(f"/api/solves/{SEED['solve_id'][0]}/certificates",
                                  headers=AUTH)
        if r.status_code == 201:
            cid = r.json()["id"]
            if path.endswith("/issue"):
                running_client().post(f"/api/certificates/{cid}/review", headers=AUTH)
            params["cert_id"] = cid
    elif path == "/api/imus/{serial}/calibrations":
        params["serial"] = SPEC["imu"]["serial"]  # the recorded campaign's IMU
    elif path == "/api/tokens" and method == "POST":
        case.body = {"name": "fuzz", "roles": ["technician"]}
    elif path == "/api/tokens/{token_id}/revoke":
        # an admin's token, revoking itself: the bench returns to the single-token mode
        row, tok = TokenStore(APP.state.storage).add("fuzz-admin", ["admin"], "fuzz")
        params["token_id"] = row["id"]
        OVERRIDE.append(tok)
    if params:
        case.path_parameters = params


def _back_to_single_token_mode() -> None:
    """A person's token ends the shared token's mode: revoke any the fuzzer made."""
    ts = TokenStore(APP.state.storage)
    for row in ts.list():
        if row["active"]:
            ts.revoke(row["id"], "fuzz")


_CLIENT: list[TestClient] = []
OVERRIDE: list[str] = []  # the token one steered case must use


def running_client() -> TestClient:
    if not _CLIENT:
        _CLIENT.append(TestClient(APP))  # shares the running app's state (no lifespan)
    return _CLIENT[0]


# The live stream never ends by itself; it is exercised in test_api_flow/test_events.
@schema.exclude(path="/api/events").parametrize()
@settings(max_examples=10, deadline=None,
          suppress_health_check=list(HealthCheck))
def test_no_5xx_and_a_detail_on_every_4xx(case):
    OVERRIDE.clear()
    _steer(case)
    token = OVERRIDE[0] if OVERRIDE else TOKEN
    case.headers = {**(case.headers or {}), "Authorization": f"Bearer {token}"}
    try:
        r = case.call()
    finally:
        _back_to_single_token_mode()
    STATUS[(case.method.upper(), case.operation.path)].append(r.status_code)
    if r.status_code == 202 and case.operation.path.endswith("/solves"):
        # A real solve was queued: cancel it (the test is about the API, not the solver).
        try:
            APP.state.jobs.cancel(str(r.json()["id"]))
        except (KeyError, ValueError):
            pass  # already finished
    assert r.status_code < 500, (case.method, case.path, r.status_code, r.text[:300])
    if 400 <= r.status_code < 500:
        body = r.json()
        assert isinstance(body, dict) and body.get("detail"), (r.status_code, r.text[:300])


def test_every_mutating_route_reached_2xx():
    declared = {(m.upper(), p) for p, ops in APP.openapi()["paths"].items() for m in ops}
    mutating = {(m, p) for (m, p) in STATUS
                if m in ("POST", "PUT", "PATCH", "DELETE") and (m, p) in declared}
    assert len(mutating) >= 8, sorted(STATUS)
    missing = sorted(k for k in mutating if not any(200 <= s < 300 for s in STATUS[k]))
    assert missing == [], {k: sorted(set(STATUS[k])) for k in missing}
    # The {id} GET routes reached real resources too, not only 404/422.
    # The noise report of a static run needs a sealed static dataset, which only a recording
    # makes (imports are plate-to-plate): here those two routes reach 404/409 (a plate dataset:
    # "not a static run"); tests/test_noise_static.py records one and gets 200 from both.
    needs_static_run = {("GET", "/api/datasets/{dataset_id}/noise"),
                        ("GET", "/api/datasets/{dataset_id}/noise.yaml")}
    gets = [k for k in STATUS if k[0] == "GET" and "{" in k[1] and k in declared
            and k not in needs_static_run]
    for k in needs_static_run & set(STATUS):
        assert set(STATUS[k]) <= {404, 409, 422}, (k, sorted(set(STATUS[k])))
    never = sorted(k for k in gets if not any(s == 200 for s in STATUS[k]))
    assert gets and never == [], {k: sorted(set(STATUS[k])) for k in never}
