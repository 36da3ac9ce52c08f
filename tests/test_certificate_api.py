"""History lists and the certificate register over REST: draft -> reviewed -> issued with who
and when, an issued certificate frozen and verifiable by its sha256, a superseding one naming
the one it replaces, NOT VALID drafts that cannot be issued, an old database opening."""

from __future__ import annotations

import hashlib
import sqlite3
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from helpers.documents import result_doc

from benchd.app import create_app
from benchd.settings import load_settings
from solver.model import Calibration

TOKEN = "cert-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cert-api")
    s = load_settings(None, data_dir=tmp, token=TOKEN, sim_speed=8.0, sim_rate_hz=100.0,
                      lab={"name": "Nav Lab", "address": "Bench 2", "accreditation": "X-123",
                           "plate_certificates": {"level": "PLATE-CERT-7"}})
    with TestClient(create_app(s)) as c:
        deadline = time.monotonic() + 30
        while not c.get("/api/device").json()["connected"] and time.monotonic() < deadline:
            time.sleep(0.05)
        yield c


SPEC = {"imu": {"serial": "SN-1", "model": "FOG"},
        "site": {"latitude_deg": 45.0, "longitude_deg": 7.0, "height_m": 200.0},
        "sample_kind": "rate", "sample_rate_hz": 100.0,
        "plates": {"level": {"roll_deg": 0, "pitch_deg": 0, "yaw_deg": 0}},
        "noise": {"arw_deg_per_sqrt_h": 0.01, "vrw_m_per_s_per_sqrt_h": 0.05,
                  "plate_repeatability_arcsec": 1.0}}


def _solve(c: TestClient, result: dict) -> tuple[int, int]:
    spec = {**SPEC, "initial_calibration": Calibration.nominal().to_dict(),
            "customer": "ACME Avionics, 1 Test Street"}
    cid = c.post("/api/campaigns", json=spec, headers=AUTH).json()["id"]
    st = c.app.state.storage
    sid = st.create_solve(cid, options={"mode": "gauss-newton"}, inputs=[],
                          software_version="t").id
    st.update_solve(sid, status="done", result=result, finished_at=1.7e9)
    return cid, sid


def test_bench_config_template_matches_the_device(client: TestClient) -> None:
    cfg = client.get("/api/bench/config").json()
    dev = client.get("/api/device").json()
    t = cfg["campaign_template"]
    assert t["sample_rate_hz"] == dev["rate_hz"] and t["sample_kind"] == dev["sample_kind"]
    assert t["imu"]["serial"] and t["plates"] and cfg["limits"]["min_rest_s"] > 0
    assert t["plate_certificates"] == {"level": "PLATE-CERT-7"}


def test_lists_and_result_file(client: TestClient) -> None:
    cid, sid = _solve(client, result_doc())
    solves = client.get("/api/solves", params={"campaign_id": cid}).json()
    assert [s["id"] for s in solves] == [sid] and solves[0]["verdict"] == "ok"
    assert "result" not in solves[0]
    r = client.get(f"/api/solves/{sid}/result.json")
    assert r.status_code == 200 and r.json()["format"] == "benchd-result/1"
    assert f"solve-{sid}-result.json" in r.headers["content-disposition"]
    assert client.get("/api/datasets", params={"campaign_id": cid}).json() == []
    assert client.get("/api/datasets", params={"campaign_id": 999999}).status_code == 404
    assert client.get("/api/solves/999999/result.json").status_code == 404


def test_lifecycle_issue_freeze_verify_supersede(client: TestClient) -> None:
    cid, sid = _solve(client, result_doc())
    c1 = client.post(f"/api/solves/{sid}/certificates", headers=AUTH).json()
    assert c1["status"] == "draft" and c1["valid"] and c1["created_by"] == "technician"
    # Issue before review: refused, nothing changed.
    r = client.post(f"/api/certificates/{c1['id']}/issue", headers=AUTH)
    assert r.status_code == 409 and "after review" in r.json()["detail"]
    assert client.post(f"/api/certificates/{c1['id']}/review").status_code == 401
    rv = client.post(f"/api/certificates/{c1['id']}/review", headers=AUTH).json()
    assert rv["status"] == "reviewed" and rv["reviewed_by"] == "technician"
    iss = client.post(f"/api/certificates/{c1['id']}/issue", headers=AUTH).json()
    assert iss["status"] == "issued" and iss["issued_at"] >= rv["reviewed_at"]
    page = client.get(f"/api/certificates/{c1['id']}/certificate.html")
    assert hashlib.sha256(page.content).hexdigest() == iss["sha256"]
    assert page.headers["x-certificate-sha256"] == iss["sha256"]
    text = page.text
    for needle in (c1["number"], "Nav Lab", "X-123", "ACME Avionics", "PLATE-CERT-7",
                   "Reviewed", "technician", "Uncertainty budget",
                   'counter(page) " of " counter(pages)'):
        assert needle in text, needle
    # Frozen: a second render gives the same bytes, and no step applies any more.
    assert client.get(f"/api/certificates/{c1['id']}/certificate.html").content == page.content
    assert client.post(f"/api/certificates/{c1['id']}/review", headers=AUTH).status_code == 409
    v = client.get("/api/certificates/verify", params={"sha256": iss["sha256"]}).json()
    assert v["verified"] and v["number"] == c1["number"]
    assert client.get(f"/api/certificates/{c1['id']}/verify").json()["verified"] is True
    bad = hashlib.sha256(page.content + b" ").hexdigest()
    assert client.get("/api/certificates/verify", params={"sha256": bad}).status_code == 404
    # A superseding certificate names the one it replaces; issuing it withdraws the old.
    c2 = client.post(f"/api/solves/{sid}/certificates", json={"supersedes_id": c1["id"]},
                     headers=AUTH).json()
    client.post(f"/api/certificates/{c2['id']}/review", headers=AUTH)
    client.post(f"/api/certificates/{c2['id']}/issue", headers=AUTH)
    new = client.get(f"/api/certificates/{c2['id']}/certificate.html").text
    assert f"certificate {c1['number']} issued" in new
    old = client.get(f"/api/certificates/{c1['id']}").json()
    assert old["status"] == "superseded" and old["superseded_by_id"] == c2["id"]
    # The old one's bytes did not change.
    assert client.get(f"/api/certificates/{c1['id']}/certificate.html").content == page.content
    listed = client.get("/api/solves", params={"campaign_id": cid}).json()[0]["certificates"]
    assert [x["status"] for x in listed] == ["superseded", "issued"]


def test_not_valid_stays_a_draft(client: TestClient) -> None:
    _, sid = _solve(client, result_doc("not determined", ("gyro.quadratic.x",)))
    c = client.post(f"/api/solves/{sid}/certificates", headers=AUTH).json()
    assert c["valid"] is False and c["verdict"] == "not determined"
    r = client.post(f"/api/certificates/{c['id']}/review", headers=AUTH)
    assert r.status_code == 409 and "NOT VALID AS A CALIBRATION" in r.json()["detail"]
    text = client.get(f"/api/certificates/{c['id']}/certificate.html").text
    assert text.count("NOT VALID AS A CALIBRATION") >= 2  # banner and every page's footer
    assert "16 directions are not observable" in text
    assert "not determined" in text
    # An old result (no quality) with unobservable directions is not valid either.
    old = result_doc(None)
    old["unobservable"] = ["gyro.quadratic.x + accel.bias.z"] * 16
    _, sid2 = _solve(client, old)
    c2 = client.post(f"/api/solves/{sid2}/certificates", headers=AUTH).json()
    assert c2["valid"] is False and c2["verdict"] == "not determined"


def test_pdf_without_chromium_says_why(tmp_path) -> None:
    s = load_settings(None, data_dir=tmp_path, token=TOKEN, sim_speed=8.0,
                      chromium_path=tmp_path / "no-chromium")
    with TestClient(create_app(s)) as c:
        _, sid = _solve(c, result_doc())
        cert = c.post(f"/api/solves/{sid}/certificates", headers=AUTH).json()
        r = c.get(f"/api/certificates/{cert['id']}/certificate.pdf")
        assert r.status_code == 503 and "chromium_path" in r.json()["detail"]


def test_database_of_the_previous_schema_opens(tmp_path) -> None:
    """A database created before the certificates table existed (and before Alembic) is
    refused at start, naming `benchd db upgrade`; the upgrade gives it the table."""
    from sqlalchemy import create_engine

    from benchd.dbmigrate import SchemaBehind, upgrade
    from benchd.storage import Storage

    url = f"sqlite:///{tmp_path / 'old.sqlite'}"
    # release 0.1.0's frozen DDL without its certificates table: a release before that one
    ddl = (Path(__file__).parent / "data" / "schema_v0" / "sqlite.sql").read_text()
    con = sqlite3.connect(tmp_path / "old.sqlite")
    con.executescript(ddl.replace("CREATE TABLE certificates", "CREATE TEMP TABLE certificates")
                      .replace("CREATE INDEX ix_certificates_solve",
                               "CREATE INDEX temp.ix_certificates_solve"))
    con.commit()
    con.close()
    with pytest.raises(SchemaBehind, match="benchd db upgrade"):
        Storage(url, data_dir=tmp_path)
    engine = create_engine(url)
    upgrade(engine)
    engine.dispose()
    st = Storage(url, data_dir=tmp_path)
    from benchd.certificates_store import CertificateStore

    assert CertificateStore(st).list() == []
    st.close()


def test_lab_section_from_toml_wins_over_the_flat_keys(tmp_path) -> None:
    cfg = tmp_path / "benchd.toml"
    cfg.write_text('lab_name = "old"\nlab_address = "Old Road"\n[lab]\nname = "Nav Lab"\n'
                   'accreditation = "ACCR 1234"\nplate_certificates = { level = "PLT-1" }\n')
    lab = load_settings(cfg).lab_identity()
    assert lab["name"] == "Nav Lab" and lab["address"] == "Old Road"
    assert lab["accreditation"] == "ACCR 1234" and lab["plate_certificates"] == {"level": "PLT-1"}
