"""A campaign's noise model from a noise report through the daemon's campaign API (issue 14
item 3): an uploaded benchd-noise/1 document is stored compact with the campaign, a bad
one is refused naming the field, a static-run reference must name a static run."""

from conftest import AUTH
from helpers.documents import noise_report_doc

from drivers.sim.imu import SimulatedImu


def _spec(client):
    return SimulatedImu(rate_hz=100.0).campaign_fields()


def test_campaign_api_takes_a_noise_report(client):
    spec = _spec(client)
    rep = {**noise_report_doc(),
           "allan": {"tau_s": [1.0], "gyro": [[1.0]] * 3, "accel": [[1.0]] * 3}}
    r = client.post("/api/campaigns", json={**spec, "noise_report": rep}, headers=AUTH)
    assert r.status_code == 201, r.text
    got = client.get(f"/api/campaigns/{r.json()['id']}").json()
    stored = got["spec"]["noise_report"]
    assert stored["gyro"] == rep["gyro"] and "allan" not in stored
    # bias terms typed into noise are kept too
    noise = {**spec["noise"], "gyro_rate_random_walk_deg_per_h_per_sqrt_h": [1.0, 2.0, 3.0]}
    r = client.post("/api/campaigns", json={**spec, "noise": noise}, headers=AUTH)
    assert r.status_code == 201, r.text
    assert r.json()["spec"]["noise"]["gyro_rate_random_walk_deg_per_h_per_sqrt_h"] == [1, 2, 3]
    # without one: stored as before (no key)
    r = client.post("/api/campaigns", json=spec, headers=AUTH)
    assert "noise_report" not in r.json()["spec"]


def test_campaign_api_refuses_bad_noise_reports(client):
    spec = _spec(client)
    bad = noise_report_doc()
    bad["gyro"]["arw_deg_per_sqrt_h"] = [None, 0.01, 0.01]
    r = client.post("/api/campaigns", json={**spec, "noise_report": bad}, headers=AUTH)
    assert r.status_code == 422
    assert "noise_report.gyro.arw_deg_per_sqrt_h: not resolved on axis x" in r.text
    r = client.post("/api/campaigns", json={**spec, "noise_report": {"format": "x"}},
                    headers=AUTH)
    assert r.status_code == 422 and "benchd-noise/1" in r.text
    r = client.post("/api/campaigns", json={**spec, "noise_report": {"dataset_id": "a"}},
                    headers=AUTH)
    assert r.status_code == 422 and "noise_report.dataset_id" in r.text
    r = client.post("/api/campaigns", json={**spec, "noise_report": {"dataset_id": 999}},
                    headers=AUTH)
    assert r.status_code == 404
    noise = {**spec["noise"], "accel_bias_instability_ug": [1.0, -1.0, 1.0]}
    r = client.post("/api/campaigns", json={**spec, "noise": noise}, headers=AUTH)
    assert r.status_code == 422 and "accel_bias_instability_ug" in r.text


def test_campaign_api_takes_a_thermal_request(client):
    spec = _spec(client)
    r = client.post("/api/campaigns", json={**spec, "thermal": {"order": 2,
                                                                 "reference_temp_c": 30}},
                    headers=AUTH)
    assert r.status_code == 201, r.text
    assert r.json()["spec"]["thermal"] == {"order": 2, "reference_temp_c": 30}
    r = client.post("/api/campaigns", json={**spec, "thermal": {"order": 4}}, headers=AUTH)
    assert r.status_code == 422 and "campaign.thermal.order: expected one of [1, 2]" in r.text
