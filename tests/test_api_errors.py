"""401 / 404 / 422 / 409 per route, with no device attached (the API must answer anyway)."""

from __future__ import annotations

import copy

import pytest

from solver.model import Calibration

BACKENDS = ("sqlite", "postgresql")  # the same answers on both engines (docs/lab.md)

TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}

SPEC = {
    "imu": {"serial": "SN1", "model": "FOG-Q"},
    "site": {"latitude_deg": 35.7, "longitude_deg": 51.4, "height_m": 1200.0},
    "sample_kind": "rate",
    "sample_rate_hz": 200.0,
    "plates": {"level": {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0}},
    "noise": {"arw_deg_per_sqrt_h": 0.01, "vrw_m_per_s_per_sqrt_h": 0.05,
              "plate_repeatability_arcsec": 1.0},
    "initial_calibration": Calibration.nominal().to_dict(),
}


@pytest.fixture
def client(make_client, tmp_path):
    return make_client(token=TOKEN,
                       device_url=f"serial://{tmp_path}/no-such-tty?format=kvh1750&rate=200")


POSTS = [
    ("/api/campaigns", SPEC),
    ("/api/campaigns/1/datasets", {"plate": "level"}),
    ("/api/datasets/1/actions", {"action": "locked"}),
    ("/api/campaigns/1/solves", {"mode": "gauss-newton", "velocity_only": False}),
    ("/api/solves/1/cancel", None),
]


@pytest.mark.parametrize("path,body", POSTS)
def test_every_post_needs_the_token(client, path, body):
    r = client.post(path, json=body)
    assert r.status_code == 401 and "Bearer" in r.json()["detail"]
    r = client.post(path, json=body, headers={"Authorization": "Bearer wrong-token"})
    assert r.status_code == 401 and r.json()["detail"] == "invalid bearer token"
    r = client.post("/api/campaigns/import", files={"file": ("c.zip", b"PK")})
    assert r.status_code == 401


@pytest.mark.parametrize("path", [
    "/api/campaigns/99", "/api/campaigns/99/export", "/api/datasets/99",
    "/api/datasets/99/samples.csv", "/api/solves/99", "/api/solves/99/certificate.html",
])
def test_unknown_ids_are_404(client, path):
    r = client.get(path)
    assert r.status_code == 404 and "99" in r.json()["detail"]


@pytest.mark.parametrize("path,body", [
    ("/api/campaigns/99/datasets", {"plate": "level"}),
    ("/api/datasets/99/actions", {"action": "abort"}),
    ("/api/campaigns/99/solves", {"mode": "paper"}),
    ("/api/solves/99/cancel", None),
])
def test_unknown_ids_are_404_on_post(client, path, body):
    r = client.post(path, json=body, headers=AUTH)
    assert r.status_code == 404 and "99" in r.json()["detail"]


def _bad(**changes):
    spec = copy.deepcopy(SPEC)
    for k, v in changes.items():
        spec[k] = v
    return spec


@pytest.mark.parametrize("body,needle", [
    (_bad(sample_kind="ratez"), "sample_kind"),
    (_bad(sample_rate_hz=-1), "sample_rate_hz"),
    (_bad(plates={}), "plates"),
    (_bad(site={"latitude_deg": 95, "longitude_deg": 0, "height_m": 0}), "latitude_deg"),
    (_bad(initial_calibration={"gyro": {}}), "initial_calibration.gyro"),
    (_bad(datasets=[{"file": "a.csv", "plate": "level"}]), "datasets"),
])
def test_invalid_campaign_bodies_are_422_naming_the_field(client, body, needle):
    r = client.post("/api/campaigns", json=body, headers=AUTH)
    assert r.status_code == 422
    assert needle in str(r.json()["detail"])
    assert client.get("/api/campaigns").json() == []  # nothing stored


def test_invalid_action_and_solve_bodies_are_422(client):
    cid = client.post("/api/campaigns", json=SPEC, headers=AUTH).json()["id"]
    r = client.post("/api/datasets/1/actions", json={"action": "jump"}, headers=AUTH)
    assert r.status_code == 422
    r = client.post(f"/api/campaigns/{cid}/solves", json={"mode": "newton"}, headers=AUTH)
    assert r.status_code == 422
    r = client.post(f"/api/campaigns/{cid}/datasets", json={"plate": "nose"}, headers=AUTH)
    # No device is open: 409 says so before the plate is even looked at.
    assert r.status_code == 409 and "no device" in r.json()["detail"]


def test_conflicts_without_data_are_409(client):
    cid = client.post("/api/campaigns", json=SPEC, headers=AUTH).json()["id"]
    r = client.post(f"/api/campaigns/{cid}/solves", json={}, headers=AUTH)
    assert r.status_code == 409 and "no complete datasets" in r.json()["detail"]
    assert client.get("/api/solves/1").status_code == 404


def test_health_device_metrics_and_page_answer_without_a_device(client):
    h = client.get("/api/health").json()
    assert h["status"] == "ok" and h["device_connected"] is False
    d = client.get("/api/device").json()
    assert d["connected"] is False and "no-such-tty" in d["error"]
    m = client.get("/metrics")
    assert m.status_code == 200 and "benchd_device_connected 0.0" in m.text
    assert client.get("/").status_code in (200, 404)
