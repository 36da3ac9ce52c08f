"""Each IMU's calibration history (issue 13 item 4): issued calibrations filed under the IMU
(GET /api/imus, /api/imus/{serial}/calibrations), the comparison of two solves
(GET /api/compare), and the page at #/imu/{serial} in Chromium (drift plots, changes in
words).  One IMU calibrated twice by real solves of simulated campaigns, its gyro x scale
drifting +15 ppm in between."""

from __future__ import annotations

import json
import time
import urllib.request
from typing import Any

import pytest
from conftest import AUTH
from fastapi.testclient import TestClient

from solver.estimator import SolveOptions, solve
from solver.io.campaign import campaign_to_dict, dataset_file_names
from solver.io.result import result_to_dict
from solver.model import PARAM_NAMES, Calibration
from solver.simulator import simulate_campaign
from solver.units import PPM

SERIAL = "SN-H1"


@pytest.fixture(scope="module")
def results() -> list[dict[str, Any]]:
    """Two result documents of SN-H1, a year apart; gyro x scale +15 ppm in between."""
    s1 = simulate_campaign("standard", seed=41, rate_hz=50.0, imu_serial=SERIAL)
    v = s1.truth.vector.copy()
    v[PARAM_NAMES.index("gyro.scale.x")] += 15 * PPM
    s2 = simulate_campaign("standard", seed=42, rate_hz=50.0, imu_serial=SERIAL,
                           truth=Calibration(v))
    return [result_to_dict(solve(s.campaign, SolveOptions(validation=False))) for s in (s1, s2)]


def _spec(serial: str = SERIAL) -> dict[str, Any]:
    sim = simulate_campaign("standard", seed=1, rate_hz=50.0, imu_serial=serial,
                            max_datasets=1)
    doc = campaign_to_dict(sim.campaign, dataset_file_names(sim.campaign))
    doc.pop("datasets")
    doc.pop("format", None)
    doc.pop("plan", None)
    return doc


def _issue(post, storage, cid: int, result: dict, finished: float,
           issue: bool = True) -> int:
    sid = storage.create_solve(cid, options={"mode": "gauss-newton"}, inputs=[],
                               software_version="t").id
    storage.update_solve(sid, status="done", result=result, finished_at=finished)
    cert = post(f"/api/solves/{sid}/certificates")
    if issue:
        post(f"/api/certificates/{cert['id']}/review")
        post(f"/api/certificates/{cert['id']}/issue")
        # as if issued when the solve finished (the register stamps the real time)
        from sqlalchemy import update

        from benchd import schema as S

        with storage.engine.begin() as conn:
            conn.execute(update(S.certificates).where(S.certificates.c.id == cert["id"])
                         .values(issued_at=finished + 3600))
    return sid


def test_history_and_compare_api(client: TestClient, results) -> None:
    def post(path: str, body: Any = None) -> dict:
        r = client.post(path, json=body, headers=AUTH)
        assert r.status_code in (200, 201), (path, r.text)
        return r.json()

    st = client.app.state.storage
    spec = _spec()
    c1, c2, c3 = (post("/api/campaigns", spec)["id"] for _ in range(3))
    s1 = _issue(post, st, c1, results[0], 1.70e9)
    s2 = _issue(post, st, c2, results[1], 1.73e9)
    s3 = _issue(post, st, c3, results[1], 1.74e9, issue=False)  # a draft: not a calibration
    other = post("/api/campaigns", _spec("SN-OTHER"))["id"]
    s_other = _issue(post, st, other, results[0], 1.75e9, issue=False)

    imus = {m["serial"]: m for m in client.get("/api/imus").json()}
    assert imus[SERIAL]["calibrations"] == 2 and imus[SERIAL]["campaigns"] == 3
    assert imus["SN-OTHER"]["calibrations"] == 0 and imus[SERIAL]["model"]
    doc = client.get(f"/api/imus/{SERIAL}/calibrations").json()
    cals = doc["calibrations"]
    assert [c["solve_id"] for c in cals] == [s1, s2] and doc["serial"] == SERIAL
    assert cals[0]["issued_at"] <= cals[1]["issued_at"]
    assert all(c["status"] == "issued" and c["valid"] and c["issued_by"] for c in cals)
    by = {p["name"]: p for p in cals[1]["parameters"]}
    want = {p["name"]: p for p in results[1]["parameters"]}
    assert set(by) == set(PARAM_NAMES)
    assert by["gyro.scale.x"]["estimate"] == want["gyro.scale.x"]["estimate"]
    assert by["gyro.scale.x"]["sigma"] == want["gyro.scale.x"]["sigma"]
    assert client.get("/api/imus/NOPE/calibrations").status_code == 404

    cmp = client.get("/api/compare", params={"a": s1, "b": s2})
    assert cmp.status_code == 200, cmp.text
    c = cmp.json()
    assert c["a"]["solve_id"] == s1 and c["since"] == cals[0]["day"] == "2023-11-14"
    assert c["until"] == "2024-10-27"
    gx = next(x for x in c["changes"] if x["name"] == "gyro.scale.x")
    assert gx["flagged"] and 10 < gx["change"] < 20
    assert gx["words"] in c["flagged"] and gx["words"].startswith("gyro x scale moved +1")
    assert f"since {cals[0]['day']}" in gx["words"]
    r = client.get("/api/compare", params={"a": s1, "b": s_other})  # another IMU's solve
    assert r.status_code == 422 and "SN-OTHER" in r.json()["detail"]
    running = st.create_solve(c3, options={}, inputs=[], software_version="t").id
    r = client.get("/api/compare", params={"a": s1, "b": running})
    assert r.status_code == 409 and "queued" in r.json()["detail"]
    assert client.get("/api/compare", params={"a": s1, "b": 999999}).status_code == 404
    assert client.get("/api/compare", params={"a": s1}).status_code == 422
    assert s3 not in [x["solve_id"] for x in cals]


def test_imu_page_shows_drift_and_changes(tmp_path, results) -> None:
    """#/imu/SN-H1 in Chromium: the issued calibrations, 30 drift plots (value ± 1σ), the
    comparison of the last two with the gyro x scale drift in words; the IMU list on the
    History section links there."""
    from helpers.browser import CHROME_ARGS, CHROMIUM, Page, sync_api
    from helpers.serve import Daemon

    from benchd.storage import Storage

    d = Daemon(tmp_path, "--sim-speed", "8", "--sim-rate", "50")
    try:
        def post(path: str, body: Any = None) -> dict:
            req = urllib.request.Request(
                d.base + path, method="POST", data=json.dumps(body or {}).encode(),
                headers={"Authorization": f"Bearer {d.token}",
                         "Content-Type": "application/json"})
            with urllib.request.urlopen(req, timeout=30) as r:
                return json.loads(r.read())

        st = Storage(f"sqlite:///{tmp_path / 'benchd.sqlite'}", data_dir=tmp_path)
        try:
            spec = _spec()
            for i, res in enumerate(results):
                cid = post("/api/campaigns", spec)["id"]
                _issue(post, st, cid, res, time.time() - 86400 * (400 - 365 * i))
        finally:
            st.close()
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROME_ARGS)
            pg = Page(browser, d, viewport={"width": 1366, "height": 900})
            try:
                page = pg.page
                page.wait_for_selector("#imu-list a", timeout=30_000)
                assert SERIAL in page.inner_text("#imu-list")
                page.click(f"#imu-list a[href='#/imu/{SERIAL}']")
                page.wait_for_function(
                    "document.querySelectorAll('#imu-drift .drift-plot canvas').length === 30"
                    " && document.getElementById('imu-flagged') !== null", timeout=60_000)
                head = page.inner_text("#imu-h")
                assert f"IMU {SERIAL}" in head and "2 issued calibrations" in head
                assert page.locator("#imu-cals tbody tr").count() == 2
                flagged = page.inner_text("#imu-flagged")
                assert "gyro x scale moved +1" in flagged and "ppm" in flagged, flagged
                assert page.locator("#imu-compare tbody tr").count() == 30
                assert page.locator("#imu-compare tr.flagged").count() >= 1
                pg.shot("imu-history")
                assert pg.errors == [], pg.errors
            finally:
                pg.close()
                browser.close()
    finally:
        d.stop()
