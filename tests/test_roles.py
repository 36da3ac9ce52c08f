"""People and roles (issue 13 item 3): per-person tokens hashed with argon2, roles per route,
every state change named after its person, the single-token mode of a one-bench setup.

The role test walks the app's OpenAPI schema: every mutating route must have a role in
benchd.roles.ROUTE_ROLES (so a new route cannot be forgotten), refuses each token whose
roles lack it with 403 naming the role, and lets the right role through.
"""

from __future__ import annotations

import re

import pytest
from conftest import AUTH, TOKEN
from fastapi.testclient import TestClient

from benchd.cli import main as cli_main
from benchd.roles import MUTATING, ROLES, ROUTE_ROLES, parse_roles
from benchd.tokens_store import TokenStore
from solver.model import Calibration

SPEC = {"imu": {"serial": "SN-R1", "model": "FOG"},
        "site": {"latitude_deg": 45.0, "longitude_deg": 7.0, "height_m": 200.0},
        "sample_kind": "rate", "sample_rate_hz": 100.0,
        "plates": {"level": {"roll_deg": 0, "pitch_deg": 0, "yaw_deg": 0}},
        "noise": {"arw_deg_per_sqrt_h": 0.01, "vrw_m_per_s_per_sqrt_h": 0.05,
                  "plate_repeatability_arcsec": 1.0},
        "initial_calibration": Calibration.nominal().to_dict()}
PEOPLE = {"technician": "ann", "engineer": "eve", "quality_manager": "quinn", "admin": "ada"}


def _bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture
def lab(client: TestClient) -> dict[str, str]:
    """One person per role, their tokens added on the database as `benchd token add` does."""
    ts = TokenStore(client.app.state.storage)
    return {role: ts.add(PEOPLE[role], [role], "setup@cli")[1] for role in ROLES}


def _mutating_routes(client: TestClient) -> list[tuple[str, str]]:
    out = []
    for path, ops in client.app.openapi()["paths"].items():
        for method in ops:
            if method.upper() in MUTATING:
                out.append((method.upper(), path))
    assert len(out) >= 11, out  # today's 9 bench routes and 2 token routes at least
    return out


def test_every_mutating_route_of_the_schema_has_a_role(client: TestClient) -> None:
    missing = [r for r in _mutating_routes(client) if r not in ROUTE_ROLES]
    assert missing == [], f"mutating routes without a role in benchd/roles.py: {missing}"
    assert set(ROUTE_ROLES.values()) <= set(ROLES)


def test_each_mutating_route_refuses_the_roles_that_lack_it(client, lab) -> None:
    for method, path in _mutating_routes(client):
        needed = ROUTE_ROLES[(method, path)]
        url = re.sub(r"\{[^}]+\}", "999999", path)  # ids that exist nowhere: nothing changes
        for role, token in lab.items():
            r = client.request(method, url, json={}, headers=_bearer(token))
            if role == needed:
                assert r.status_code not in (401, 403), (method, path, role, r.text)
            else:
                assert r.status_code == 403, (method, path, role, r.status_code, r.text)
                detail = r.json()["detail"]
                assert f"needs the role '{needed}'" in detail and PEOPLE[role] in detail, detail
        # and no token at all is 401, as before
        assert client.request(method, url, json={}).status_code == 401


def test_state_changes_name_their_person(client, lab) -> None:
    """Campaign by the engineer, dataset and its transitions by the technician, certificate
    reviewed and issued by the quality manager: each named in the audit trail and rows."""
    st = client.app.state.storage
    camp = client.post("/api/campaigns", json=SPEC, headers=_bearer(lab["engineer"]))
    assert camp.status_code == 201, camp.text
    cid = camp.json()["id"]
    ds = client.post(f"/api/campaigns/{cid}/datasets", json={"plate": "level"},
                     headers=_bearer(lab["technician"]))
    assert ds.status_code == 201, ds.text
    did = ds.json()["id"]
    ab = client.post(f"/api/datasets/{did}/actions", json={"action": "abort"},
                     headers=_bearer(lab["technician"]))
    assert ab.status_code == 200, ab.text
    trs = st.get_dataset(did).transitions
    assert trs and {t.actor for t in trs if t.to_state == "aborted"} == {"ann"}
    # a done solve (as test_certificate_api makes one) -> draft, review, issue
    from helpers.documents import result_doc

    sid = st.create_solve(cid, options={"mode": "gauss-newton"}, inputs=[],
                          software_version="t", actor="eve").id
    st.update_solve(sid, status="done", result=result_doc(), finished_at=1.7e9)
    c = client.post(f"/api/solves/{sid}/certificates", headers=_bearer(lab["engineer"]))
    assert c.status_code == 201, c.text
    cert = c.json()["id"]
    # the engineer who drafted it cannot review it; the quality manager can
    assert client.post(f"/api/certificates/{cert}/review",
                       headers=_bearer(lab["engineer"])).status_code == 403
    rv = client.post(f"/api/certificates/{cert}/review", headers=_bearer(lab["quality_manager"]))
    iss = client.post(f"/api/certificates/{cert}/issue", headers=_bearer(lab["quality_manager"]))
    assert rv.json()["reviewed_by"] == "quinn" and iss.json()["issued_by"] == "quinn"
    assert iss.json()["created_by"] == "eve"
    audit = {(a.action, a.target): a.actor for a in st.list_audit(limit=500)}
    assert audit[("create_campaign", f"campaign:{cid}")] == "eve"
    assert audit[("create_dataset", f"dataset:{did}")] == "ann"
    assert "technician" not in {a.actor for a in st.list_audit(limit=500)
                                if a.target in (f"campaign:{cid}", f"dataset:{did}")}
    # The solve's status changes are the daemon's (or a worker's) on behalf of its submitter.
    status_rows = st.list_audit(limit=500, target=f"solve:{sid}")
    status_rows = [a for a in status_rows if a.action == "solve_status"]
    assert status_rows and all(a.detail["for"] == "eve" for a in status_rows), status_rows


def test_shared_token_until_people_exist(client: TestClient) -> None:
    """One bench, one token: the shared token opens everything (audit: technician).  Once a
    person's token exists the shared token is refused, saying why."""
    r = client.post("/api/campaigns", json=SPEC, headers=AUTH)
    assert r.status_code == 201 and r.json()["created_by"] == "technician"
    ts = TokenStore(client.app.state.storage)
    row, tok = ts.add("ada", ["admin"], "setup@cli")
    r = client.post("/api/campaigns", json=SPEC, headers=AUTH)
    assert r.status_code == 401 and "per-person tokens" in r.json()["detail"]
    # an admin adds an engineer over REST; the token is in the answer once
    a = client.post("/api/tokens", json={"name": "eve", "roles": ["engineer"]},
                    headers=_bearer(tok))
    assert a.status_code == 201, a.text
    eve = a.json()["token"]
    assert "token" not in client.get("/api/tokens", headers=_bearer(tok)).json()[1]
    assert client.get("/api/tokens", headers=_bearer(eve)).status_code == 403
    assert client.get("/api/tokens").status_code == 401
    assert client.post("/api/campaigns", json=SPEC, headers=_bearer(eve)).status_code == 201
    # revoked: refused at once (the verification cache does not outlive a revocation)
    rv = client.post(f"/api/tokens/{a.json()['id']}/revoke", headers=_bearer(tok))
    assert rv.status_code == 200 and rv.json()["revoked_by"] == "ada"
    r = client.post("/api/campaigns", json=SPEC, headers=_bearer(eve))
    assert r.status_code == 401 and "revoked" in r.json()["detail"]
    # a forged secret for a real id is refused too
    forged = eve[:-4] + ("AAAA" if not eve.endswith("AAAA") else "BBBB")
    assert client.post("/api/campaigns", json=SPEC,
                       headers=_bearer(forged)).status_code == 401
    # everything revoked: back to the single-token mode
    ts.revoke(row["id"], "setup@cli")
    assert client.post("/api/campaigns", json=SPEC, headers=AUTH).status_code == 201


def test_tokens_hashed_at_rest_with_argon2(client: TestClient, tmp_path) -> None:
    st = client.app.state.storage
    ts = TokenStore(st)
    _, tok = ts.add("ann", "technician,engineer", "setup@cli")
    from sqlalchemy import select

    from benchd import schema as S

    with st.engine.connect() as conn:
        rows = conn.execute(select(S.tokens)).all()
    assert len(rows) == 1 and rows[0].hash.startswith("$argon2id$")
    assert rows[0].roles == ["technician", "engineer"]
    secret = tok.split("_", 2)[2]
    db = st.engine.url.database
    assert secret.encode() not in open(db, "rb").read()
    assert ts.verify(tok).name == "ann" and ts.verify(tok + "x") is None


def test_bad_roles_and_names_are_refused(client, lab) -> None:
    with pytest.raises(ValueError, match="allowed technician, engineer"):
        parse_roles("technician,boss")
    r = client.post("/api/tokens", json={"name": "bob", "roles": ["boss"]},
                    headers=_bearer(lab["admin"]))
    assert r.status_code == 422 and "boss" in r.json()["detail"]
    assert parse_roles("quality-manager") == ["quality_manager"]


def test_token_cli_add_list_revoke(make_client, tmp_path, capsys) -> None:
    data = tmp_path / "lab"
    assert cli_main(["token", "add", "Ann Smith", "--role", "technician",
                     "--data-dir", str(data)]) == 0
    out = capsys.readouterr().out
    tok = out.strip().splitlines()[-1]
    assert tok.startswith("bdt_1_") and "Ann Smith" in out
    assert cli_main(["token", "list", "--data-dir", str(data)]) == 0
    listed = capsys.readouterr().out
    assert "Ann Smith" in listed and "technician" in listed and tok not in listed
    c = make_client(data_dir=data, sim_rate_hz=100.0, token=TOKEN)
    camp = c.app.state.storage.create_campaign(SPEC, actor="eve")
    r = c.post(f"/api/campaigns/{camp.id}/datasets", json={"plate": "level"},
               headers=_bearer(tok))
    assert r.status_code == 201 and r.json()["created_by"] == "Ann Smith"
    assert c.post(f"/api/datasets/{r.json()['id']}/actions", json={"action": "abort"},
                  headers=_bearer(tok)).status_code == 200
    assert cli_main(["token", "revoke", "1", "--data-dir", str(data)]) == 0
    assert c.post(f"/api/campaigns/{camp.id}/datasets", json={"plate": "level"},
                  headers=_bearer(tok)).status_code == 401
    assert cli_main(["token", "revoke", "1", "--data-dir", str(data)]) == 2
    assert "already revoked" in capsys.readouterr().err
    assert cli_main(["token", "add", "x", "--role", "boss", "--data-dir", str(data)]) == 2
    assert "boss" in capsys.readouterr().err
