"""Bad input over REST and the CLI: a clear error naming what is wrong, and nothing left
behind (no campaign row, no file under the data directory, no partial output file)."""

from __future__ import annotations

import io
import json
import subprocess
import warnings
import zipfile
from pathlib import Path

import pytest
from helpers.cli import BENCHD
from helpers.rest_flow import campaign_spec

from drivers.sim.imu import SimulatedImu

TOKEN = "bad-input-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def api(make_client, tmp_path):
    return make_client(token=TOKEN, sim_rate_hz=100.0), tmp_path


def files_under(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()
            and not p.name.startswith("benchd.sqlite")}


def good_spec() -> dict:
    return {"format": "benchd-campaign/1", **campaign_spec(SimulatedImu(rate_hz=100.0), 100.0)}


@pytest.mark.parametrize("mutate, field", [
    (lambda s: s.update(sample_rate_hz="fast"), "sample_rate_hz"),
    (lambda s: s.update(sample_rate_hz=-5), "sample_rate_hz"),
    (lambda s: s["site"].update(latitude_deg=float("nan")), "latitude_deg"),
    (lambda s: s["site"].update(height_m=float("inf")), "height_m"),
    (lambda s: s["noise"].update(arw_deg_per_sqrt_h=float("-inf")), "arw_deg_per_sqrt_h"),
    (lambda s: s["plates"]["level"].update(roll_deg=float("nan")), "roll_deg"),
    (lambda s: s.update(plates={}), "plates"),
    (lambda s: s.update(sample_kind="bananas"), "sample_kind"),
    (lambda s: s.update(imu=["not", "an", "object"]), "imu"),
    (lambda s: s.update(initial_calibration={"gyro_scale_ppm": "x"}), "initial_calibration"),
])
def test_campaign_with_wrong_types_or_non_finite_numbers(api, mutate, field):
    c, data = api
    spec = good_spec()
    mutate(spec)
    # Non-finite numbers are not JSON: send them the way a sloppy client would (NaN tokens).
    body = json.dumps(spec, allow_nan=True)
    r = c.post("/api/campaigns", content=body,
               headers={**AUTH, "Content-Type": "application/json"})
    assert r.status_code == 422, (field, r.status_code, r.text[:300])
    assert field in json.dumps(r.json()["detail"]), r.text[:400]
    assert c.get("/api/campaigns").json() == []


def _zip(entries: list[tuple[str, bytes]]) -> bytes:
    buf = io.BytesIO()
    with warnings.catch_warnings(), zipfile.ZipFile(buf, "w") as z:
        warnings.simplefilter("ignore", UserWarning)  # duplicate names are the point
        for name, data in entries:
            z.writestr(zipfile.ZipInfo(name), data)
    return buf.getvalue()


CAMPAIGN = json.dumps({**good_spec(), "datasets": []}).encode()


@pytest.mark.parametrize("entries, words", [
    ([("campaign.json", CAMPAIGN), ("../evil.csv", b"t\n")], "'..' is not allowed"),
    ([("campaign.json", CAMPAIGN), ("/etc/evil.csv", b"t\n")], "absolute paths"),
    ([("campaign.json", CAMPAIGN), ("a.csv", b"1"), ("a.csv", b"2")], "duplicate entry"),
    ([("campaign.json", b"{not json")], "campaign.json"),
    ([("campaign.json", json.dumps({**good_spec(), "datasets": [
        {"file": "ds.csv", "plate": "level"}]}).encode())], "ds.csv"),
    ([("campaign.json", json.dumps({**good_spec(), "sample_rate_hz": float("nan"),
                                    "datasets": []}).encode())], "sample_rate_hz"),
    ([("readme.txt", b"hello")], "campaign.json"),
])
def test_campaign_zip_import_refuses_and_leaves_nothing(api, entries, words):
    c, data = api
    before = files_under(data)
    r = c.post("/api/campaigns/import", headers=AUTH,
               files={"file": ("c.zip", _zip(entries), "application/zip")})
    assert r.status_code == 422, r.text[:300]
    assert words in r.json()["detail"], r.json()["detail"]
    assert c.get("/api/campaigns").json() == []
    assert files_under(data) == before
    assert not (data.parent / "evil.csv").exists()


def test_not_a_zip_and_a_truncated_zip(api):
    c, data = api
    good = _zip([("campaign.json", CAMPAIGN)])
    for blob in (b"PK\x03\x04garbage", good[: len(good) // 2], b""):
        r = c.post("/api/campaigns/import", headers=AUTH,
                   files={"file": ("c.zip", blob, "application/zip")})
        assert r.status_code == 422 and r.json()["detail"], r.text[:200]
    assert c.get("/api/campaigns").json() == []


def test_zip_bomb_is_refused(api):
    c, _ = api
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("campaign.json", CAMPAIGN)
        z.writestr("big.csv", b"0" * (300 << 20))  # 300 MB of zeros, ~300 KB compressed
    r = c.post("/api/campaigns/import", headers=AUTH,
               files={"file": ("c.zip", buf.getvalue(), "application/zip")})
    assert r.status_code == 422, r.text[:200]
    assert "big.csv" in r.json()["detail"]
    assert c.get("/api/campaigns").json() == []


def test_malformed_json_bodies(api):
    c, _ = api
    for body in (b"{", b"[]", b"null", b'{"plate": 5}', b"\xff\xfe"):
        r = c.post("/api/campaigns/1/datasets", content=body,
                   headers={**AUTH, "Content-Type": "application/json"})
        assert r.status_code in (404, 422) and r.json()["detail"], (body, r.text[:200])


# --- the CLI ----------------------------------------------------------------------------------

def _kvh_bytes(n: int) -> bytes:
    import numpy as np

    from drivers.codecs import make_codec

    enc = make_codec("kvh1750")
    return enc.encode(np.arange(n), np.zeros((n, 3)), np.zeros((n, 3)), 40.0,
                      np.full(n, 0x77))


def test_decode_truncated_and_garbage_files(tmp_path):
    raw = _kvh_bytes(50)
    cut = tmp_path / "cut.bin"
    cut.write_bytes(raw[: 36 * 10 + 17])  # 10 frames and a torn one
    r = subprocess.run([BENCHD, "decode", "--format", "kvh1750", str(cut)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    rows = [json.loads(x) for x in r.stdout.splitlines() if x.strip().startswith("{")]
    assert len([x for x in rows if "seq" in x]) == 10
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 20)
    r = subprocess.run([BENCHD, "decode", "--format", "kvh1750", str(junk)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr
    r = subprocess.run([BENCHD, "decode", "--format", "kvh1750", str(tmp_path / "none.bin")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "none.bin" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("setup, words", [
    (lambda d: None, "campaign.json"),
    (lambda d: (d / "campaign.json").write_text('{"format": "benchd-campaign/1", "imu": '),
     "campaign.json"),
    (lambda d: (d / "campaign.json").write_text(json.dumps(
        {**good_spec(), "datasets": [{"file": "ds.csv", "plate": "level"}]})), "ds.csv"),
    (lambda d: ((d / "campaign.json").write_text(json.dumps(
        {**good_spec(), "datasets": [{"file": "ds.csv", "plate": "level"}]})),
        (d / "ds.csv").write_text("t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n0.01,nan,2")),
     "ds.csv"),
])
def test_solve_on_malformed_campaigns(tmp_path, setup, words):
    d = tmp_path / "camp"
    d.mkdir()
    setup(d)
    out = tmp_path / "result.json"
    r = subprocess.run([BENCHD, "solve", str(d), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr[-500:]
    assert words in r.stderr, r.stderr[-500:]
    assert not out.exists()
    # One clear error line, no traceback, nothing on stdout.
    assert len(r.stderr.strip().splitlines()) <= 3 and r.stdout.strip() == "", r.stderr
