"""Defects found by attacking the daemon (issue 16), each held by a test that failed before
the fix: hostile campaign documents, oversized bodies, DNS rebinding, tampered sealed files,
sample paths after a move, a deleted database, implausible imported values, orphaned import
folders, the seal check at start-up."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import shutil
import sqlite3
import zipfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from benchd.app import create_app
from benchd.samplefile import read_samples, to_csv_bytes
from benchd.settings import load_settings
from solver.io.campaign import write_campaign
from solver.simulator import simulate_campaign

TOKEN = "harden-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def campaign_zip_bytes(tmp_path_factory) -> bytes:
    sim = simulate_campaign("standard", seed=5, rate_hz=50.0)
    camp = dataclasses.replace(sim.campaign, datasets=sim.campaign.datasets[:2])
    root = write_campaign(tmp_path_factory.mktemp("src") / "c", camp)
    return zip_dir(root)


def zip_dir(root: Path, edit: dict[str, bytes] | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(root.rglob("*")):
            if p.is_file():
                name = p.relative_to(root).as_posix()
                zf.writestr(name, (edit or {}).get(name, p.read_bytes()))
    return buf.getvalue()


def rezip(data: bytes, edit: dict[str, bytes]) -> bytes:
    src = zipfile.ZipFile(io.BytesIO(data))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for info in src.infolist():
            zf.writestr(info.filename, edit.get(info.filename, src.read(info)))
    return buf.getvalue()


def app_for(data_dir: Path | str, **kw) -> TestClient:
    s = load_settings(None, data_dir=data_dir, token=TOKEN, sim_rate_hz=100.0, sim_speed=5.0,
                      **kw)
    return TestClient(create_app(s))


def upload(c: TestClient, blob: bytes):
    return c.post("/api/campaigns/import", headers=AUTH,
                  files={"file": ("c.zip", blob, "application/zip")})


@pytest.fixture
def api(tmp_path):
    with app_for(tmp_path / "var") as c:
        yield c, tmp_path / "var"


def deep(n: int) -> dict:
    d = x = {}
    for _ in range(n):
        x["a"] = {}
        x = x["a"]
    return d


def a_spec(c: TestClient) -> dict:
    from drivers.sim.imu import SimulatedImu

    return SimulatedImu(rate_hz=100.0).campaign_fields(100.0)


# --- 2, 9: campaign documents ------------------------------------------------------------

def test_deeply_nested_extra_key_is_refused_and_the_list_keeps_working(api):
    c, _ = api
    r = c.post("/api/campaigns", headers=AUTH, json={**a_spec(c), "notes": deep(300)})
    assert r.status_code == 422 and "nested deeper than 16 levels" in r.json()["detail"], r.text
    lst = c.get("/api/campaigns")
    assert lst.status_code == 200 and lst.json() == []  # nothing was stored
    ok = c.post("/api/campaigns", headers=AUTH, json={**a_spec(c), "notes": deep(5)})
    assert ok.status_code == 201, ok.text
    assert [x["id"] for x in c.get("/api/campaigns").json()] == [ok.json()["id"]]


def test_a_50_mb_body_gets_413_and_stores_nothing(api):
    c, _ = api
    body = json.dumps({**a_spec(c), "blob": "x" * (50 << 20)})
    r = c.post("/api/campaigns", headers={**AUTH, "Content-Type": "application/json"},
               content=body)
    assert r.status_code == 413 and "larger than 1048576 bytes" in r.json()["detail"]
    # Under the body limit but above the stored-document limit: 422 naming the limit.
    r = c.post("/api/campaigns", headers=AUTH, json={**a_spec(c), "blob": "x" * 300_000})
    assert r.status_code == 422 and "at most 262144 are stored" in r.json()["detail"]
    many = {f"k{i}": i for i in range(40)}
    r = c.post("/api/campaigns", headers=AUTH, json={**a_spec(c), **many})
    assert r.status_code == 422 and "40 unknown keys" in r.json()["detail"]
    assert c.get("/api/campaigns").json() == []


def test_import_of_a_deep_or_huge_campaign_json_is_refused(api, campaign_zip_bytes):
    c, data = api
    doc = json.loads(zipfile.ZipFile(io.BytesIO(campaign_zip_bytes)).read("campaign.json"))
    text = json.dumps({**doc, "notes": "NOTES"})
    for extra, words in ((json.dumps(deep(300)), "nested deeper than 16 levels"),
                         ("[" * 1000 + "]" * 1000, "nested too deeply")):
        blob = rezip(campaign_zip_bytes, {"campaign.json": text.replace(
            '"NOTES"', extra).encode()})
        r = upload(c, blob)
        assert r.status_code == 422 and words in r.json()["detail"], r.text[:300]
    assert c.get("/api/campaigns").json() == []
    assert not any(p.is_file() for p in (data / "samples").rglob("*"))


# --- 11: implausible values ----------------------------------------------------------------

def test_import_refuses_samples_beyond_the_physical_range(api, campaign_zip_bytes):
    c, data = api
    zf = zipfile.ZipFile(io.BytesIO(campaign_zip_bytes))
    name = sorted(n for n in zf.namelist() if n.endswith(".csv"))[0]
    lines = zf.read(name).decode().splitlines()
    cols = lines[6].split(",")
    cols[5] = "1e308"  # ay on line 7 (line 1 is the header)
    lines[6] = ",".join(cols)
    r = upload(c, rezip(campaign_zip_bytes, {name: ("\n".join(lines) + "\n").encode()}))
    assert r.status_code == 422, r.text[:300]
    assert f"{name} line 7: ay = 1e+308 is beyond the sensor's physical range" in \
        r.json()["detail"], r.json()["detail"]
    assert c.get("/api/campaigns").json() == []


# --- 3: DNS rebinding, bounded downloads --------------------------------------------------

def test_host_header_must_be_a_configured_name(api):
    c, _ = api
    r = c.get("/api/campaigns", headers={"Host": "rebind.attacker.example"})
    assert r.status_code == 400
    assert c.get("/api/campaigns", headers={"Host": "localhost:8765"}).status_code == 200
    assert c.get("/api/health", headers={"Host": "127.0.0.1"}).status_code == 200


def test_configured_host_names_are_accepted(tmp_path):
    with app_for(tmp_path, allowed_hosts=["bench7.lab.example"]) as c:
        assert c.get("/api/health", headers={"Host": "bench7.lab.example"}).status_code == 200
        assert c.get("/api/health", headers={"Host": "localhost"}).status_code == 400


def test_samples_csv_streams_the_verified_file_and_refuses_a_tampered_one(
        api, campaign_zip_bytes):
    c, _ = api
    r = upload(c, campaign_zip_bytes)
    assert r.status_code == 201, r.text[:300]
    ds = r.json()["datasets"][0]
    got = c.get(f"/api/datasets/{ds['id']}/samples.csv")
    assert got.status_code == 200
    sf = read_samples(ds["sample_path"])
    assert got.content == to_csv_bytes(sf, "x", ds["plate"])  # byte for byte
    # One slot per heavy download: with every slot taken the next gets 503 at once.
    slots = c.app.state.downloads
    for _ in range(slots.n):
        slots.take()
    try:
        busy = c.get(f"/api/datasets/{ds['id']}/samples.csv")
        assert busy.status_code == 503 and busy.headers["retry-after"]
        assert c.get(f"/api/campaigns/{r.json()['id']}/export").status_code == 503
    finally:
        for _ in range(slots.n):
            slots.give()
    assert slots.active == 0
    # One flipped byte in the sealed file: every read path refuses it.
    p = Path(ds["sample_path"])
    b = bytearray(p.read_bytes())
    b[-20] ^= 0x01
    p.write_bytes(bytes(b))
    bad = c.get(f"/api/datasets/{ds['id']}/samples.csv")
    assert bad.status_code == 409 and "does not match its stored sha256" in bad.json()["detail"]
    exp = c.get(f"/api/campaigns/{r.json()['id']}/export")
    assert exp.status_code == 409 and "sha256" in exp.json()["detail"]
    assert slots.active == 0  # refused downloads give their slot back


def test_seal_check_at_start_up_reports_a_changed_file(tmp_path, campaign_zip_bytes):
    with app_for(tmp_path) as c:
        ds = upload(c, campaign_zip_bytes).json()["datasets"]
        h = c.get("/api/health").json()
        assert h["status"] == "ok" and h["problems"] == []
    p = Path(ds[1]["sample_path"])
    p.write_bytes(p.read_bytes()[:-3] + b"xyz")
    with app_for(tmp_path) as c:
        c.app.state.seals.join(30)
        h = c.get("/api/health").json()
        assert h["seals"]["state"] == "done" and h["seals"]["checked"] == 2
        assert h["seals"]["n_bad"] == 1 and h["seals"]["bad"][0]["id"] == ds[1]["id"]
        assert h["status"] == "degraded" and "do not match their sha256" in h["problems"][0]


# --- 5: sample paths relative to the data dir ----------------------------------------------

def test_restart_from_another_directory_finds_every_sample_file(tmp_path, campaign_zip_bytes,
                                                                 monkeypatch):
    a = tmp_path / "a"
    a.mkdir()
    monkeypatch.chdir(a)
    with app_for("var") as c:  # relative data dir, as `make run` has it
        cid = upload(c, campaign_zip_bytes).json()["id"]
    monkeypatch.chdir(tmp_path)
    with app_for(a / "var") as c:  # another working directory, the same data
        ds = c.get(f"/api/campaigns/{cid}").json()["datasets"]
        assert all(Path(d["sample_path"]).is_file() for d in ds)
        assert c.get(f"/api/datasets/{ds[0]['id']}/samples.csv").status_code == 200
        assert c.get(f"/api/campaigns/{cid}/export").status_code == 200
    rows = sqlite3.connect(a / "var" / "benchd.sqlite").execute(
        "select sample_path from datasets").fetchall()
    assert all(not Path(p).is_absolute() and p.startswith("samples/") for (p,) in rows), rows


def test_rows_of_older_versions_are_resolved_and_rewritten(tmp_path, campaign_zip_bytes):
    with app_for(tmp_path / "var") as c:
        cid = upload(c, campaign_zip_bytes).json()["id"]
    db = sqlite3.connect(tmp_path / "var" / "benchd.sqlite")
    (id1, p1), (id2, p2) = db.execute("select id, sample_path from datasets order by id")
    # What older versions stored: relative to the old working directory, and absolute
    # under a mount point that has since moved.
    db.execute("update datasets set sample_path=? where id=?", (f"var/{p1}", id1))
    db.execute("update datasets set sample_path=? where id=?", (f"/mnt/old/var/{p2}", id2))
    db.commit()
    with app_for(tmp_path / "var") as c:
        assert c.app.state.paths_normalized == 2
        assert c.get(f"/api/campaigns/{cid}/export").status_code == 200
    assert [p for (p,) in db.execute("select sample_path from datasets order by id")] == [p1, p2]


# --- 6: the database deleted under the running daemon --------------------------------------

def test_a_deleted_database_is_noticed_and_writes_are_refused(api):
    c, data = api
    assert c.post("/api/campaigns", headers=AUTH, json=a_spec(c)).status_code == 201
    for f in data.glob("benchd.sqlite*"):
        f.unlink()
    h = c.get("/api/health").json()
    assert h["status"] == "degraded" and "was deleted" in h["problems"][0]
    r = c.post("/api/campaigns", headers=AUTH, json=a_spec(c))
    assert r.status_code == 503 and "was deleted" in r.json()["detail"]
    r = c.post("/api/campaigns/1/datasets", headers=AUTH, json={"plate": "level"})
    assert r.status_code == 503, r.text


# --- 10: orphaned import folders -----------------------------------------------------------

def test_orphan_import_folders_are_removed_at_start_up(tmp_path, campaign_zip_bytes):
    with app_for(tmp_path) as c:
        ds = upload(c, campaign_zip_bytes).json()["datasets"]
    kept = Path(ds[0]["sample_path"]).parent
    # What a kill -9 between the sample files and the commit leaves behind.
    orphan = tmp_path / "samples" / "imported" / "0123456789abcdef"
    orphan.mkdir()
    shutil.copy(ds[0]["sample_path"], orphan / "001.samples")
    tmp = tmp_path / "samples" / "imported" / ".tmp-import-x"
    (tmp / "x").mkdir(parents=True)
    with app_for(tmp_path) as c:
        assert sorted(c.app.state.orphans_removed) == [".tmp-import-x", orphan.name]
    assert not orphan.exists() and not tmp.exists() and kept.is_dir()
    assert sorted(os.listdir(kept)) == ["001.samples", "002.samples"]
