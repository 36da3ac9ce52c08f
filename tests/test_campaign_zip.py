"""Campaign zip import/export: round trip bit-exact, hostile zips rejected leaving nothing."""

from __future__ import annotations

import dataclasses
import io
import stat
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

from benchd.campaign_zip import (
    CampaignZipError,
    ZipLimits,
    campaign_from_storage,
    export_campaign_zip,
    import_campaign_zip,
    read_campaign_zip,
)
from benchd.protocol import Action, DatasetProtocol, Stillness
from benchd.samplefile import SampleWriter, records_from_dataset
from benchd.storage import Storage
from solver.io.campaign import campaign_to_dict, read_campaign, write_campaign
from solver.simulator import simulate_campaign


@pytest.fixture(scope="module")
def sim_campaign():
    sim = simulate_campaign("standard", seed=3, rate_hz=50.0)
    # Three datasets, one per plate pose, keep the test fast.
    picks = [sim.campaign.datasets[i] for i in (0, 10, 20)]
    return dataclasses.replace(sim.campaign, datasets=tuple(picks))


@pytest.fixture
def campaign_dir(tmp_path, sim_campaign):
    d = write_campaign(tmp_path / "src" / "mycampaign", sim_campaign)
    doc = (d / "campaign.json").read_text()
    (d / "campaign.json").write_text(doc.replace('"format"', '"operator": "ann",\n "format"', 1))
    return d


def zip_dir(root: Path, prefix: str = "") -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(root.rglob("*")):
            if p.is_file():
                zf.write(p, prefix + p.relative_to(root).as_posix())
    return buf.getvalue()


@pytest.fixture
def store(tmp_path):
    s = Storage(data_dir=tmp_path / "var")
    yield s
    s.close()


def assert_same_campaign(a, b):
    assert (a.imu_serial, a.imu_model, a.sample_kind, a.sample_rate_hz) == (
        b.imu_serial, b.imu_model, b.sample_kind, b.sample_rate_hz)
    assert a.site == b.site and dict(a.plates) == dict(b.plates) and a.noise == b.noise
    np.testing.assert_array_equal(a.initial_calibration.vector, b.initial_calibration.vector)
    assert len(a.datasets) == len(b.datasets)
    for x, y in zip(a.datasets, b.datasets, strict=True):
        assert x.plate == y.plate and x.n == y.n
        np.testing.assert_array_equal(x.gyro, y.gyro)  # bit-exact
        np.testing.assert_array_equal(x.accel, y.accel)


@pytest.mark.parametrize("prefix", ["", "mycampaign/"])
def test_import_export_round_trip(store, tmp_path, campaign_dir, sim_campaign, prefix):
    data = zip_dir(campaign_dir, prefix)
    camp = import_campaign_zip(store, data, tmp_path / "samples", actor="ann")
    assert camp.imu_serial == sim_campaign.imu_serial and camp.spec["operator"] == "ann"
    assert [d.state for d in camp.datasets] == ["complete"] * 3
    assert [d.plate for d in camp.datasets] == [d.plate for d in sim_campaign.datasets]
    assert all(v.ok for v in store.verify_sealed(camp.id))
    # The daemon's view of the stored campaign equals the imported directory, bit for bit.
    daemon_view, rows = campaign_from_storage(store, camp.id)
    assert_same_campaign(daemon_view, read_campaign(campaign_dir))
    out = export_campaign_zip(store, camp.id)
    assert out == export_campaign_zip(store, camp.id)  # deterministic bytes
    exported, doc = read_campaign_zip(out)
    assert_same_campaign(exported, sim_campaign)
    assert doc["operator"] == "ann"
    with zipfile.ZipFile(io.BytesIO(out)) as zf:
        names = zf.namelist()
    assert "campaign.json" in names and "benchd-datasets.json" in names
    assert [f"ds{r.id:04d}.csv" for r in rows] == [d.name for d in exported.datasets]


def test_recorded_dataset_exports_exactly(store, tmp_path, sim_campaign):
    """A dataset recorded through the protocol and a sample file exports to the same CSV
    numbers the solver reads."""
    spec = campaign_to_dict(dataclasses.replace(sim_campaign, datasets=()), [])
    camp = store.create_campaign(spec)
    src = sim_campaign.datasets[0]
    ds = store.create_dataset(camp.id, src.plate)
    path = tmp_path / "rec.samples"
    store.set_sample_path(ds.id, str(path))
    p = DatasetProtocol(src.plate)
    w = SampleWriter(path, {"sample_kind": src.sample_kind, "sample_rate_hz": src.rate_hz})
    rec = records_from_dataset(src, t0=100.0)
    for tr in p.handle(Stillness(100.0, True, 2.0), 0) + p.handle(Action("locked"), 0):
        store.record_transition(ds.id, tr)
    w.append(rec)
    for ev in (Stillness(106.0, True, 8.0), Action("unlocked"), Stillness(110.0, False),
               Stillness(150.0, True, 1.0), Action("locked"), Stillness(156.0, True, 7.0)):
        for tr in p.handle(ev, 0):
            if tr.to_state == "complete":
                info = w.seal()
                store.seal_dataset(ds.id, info.sha256, info.n_samples, transition=tr)
            else:
                store.record_transition(ds.id, tr)
    assert store.get_dataset(ds.id).state == "complete"
    exported, _ = read_campaign_zip(export_campaign_zip(store, camp.id))
    [got] = exported.datasets
    np.testing.assert_array_equal(got.gyro, src.gyro)
    np.testing.assert_array_equal(got.accel, src.accel)
    # A corrupted sample file is refused, not exported.
    raw = bytearray(path.read_bytes())
    raw[-3] ^= 1
    path.write_bytes(bytes(raw))
    with pytest.raises(CampaignZipError, match="does not match its stored sha256"):
        export_campaign_zip(store, camp.id)


def test_export_needs_complete_datasets(store, sim_campaign):
    spec = campaign_to_dict(dataclasses.replace(sim_campaign, datasets=()), [])
    camp = store.create_campaign(spec)
    store.create_dataset(camp.id, "level")
    with pytest.raises(CampaignZipError, match="no datasets in state"):
        export_campaign_zip(store, camp.id)


def _zip(entries: list[tuple[zipfile.ZipInfo | str, bytes]]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, data in entries:
            zf.writestr(info, data)
    return buf.getvalue()


def _link(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name)
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info


@pytest.mark.filterwarnings("ignore:Duplicate name")
@pytest.mark.parametrize(
    "entries,match,limits",
    [
        ([("../evil.csv", b"x"), ("campaign.json", b"{}")], r"'\.\.' is not allowed", None),
        ([("/etc/evil", b"x")], "absolute paths", None),
        ([("C:/evil", b"x")], "absolute paths", None),
        ([("a\\b.csv", b"x")], "backslashes", None),
        ([("campaign.json", b"{}"), ("campaign.json", b"{}")], "duplicate entry", None),
        ([(_link("ds01.csv"), b"/etc/passwd"), ("campaign.json", b"{}")], "symbolic links",
         None),
        ([("bomb.csv", b"\0" * (8 * (1 << 20)))], "compression ratio", None),
        ([("big.csv", b"1" * 5000)], "exceeds the limit of 1000 bytes",
         ZipLimits(max_entry_bytes=1000)),
        ([(f"f{i}.csv", b"x") for i in range(5)], "5 entries; at most 4", ZipLimits(max_entries=4)),
        ([("a/campaign.json", b"{}"), ("b/x.csv", b"x")], "no campaign.json", None),
        ([("a", b"x"), ("a/b", b"y")], "both a file and a directory", None),
    ],
)
def test_hostile_zips_rejected_leave_nothing(store, tmp_path, monkeypatch, entries, match,
                                             limits):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    samples = tmp_path / "samples"
    with pytest.raises(CampaignZipError, match=match):
        import_campaign_zip(store, _zip(entries), samples, limits=limits)
    assert list((tmp_path / "tmp").iterdir()) == []
    assert not samples.exists() or not any(samples.rglob("*.samples"))
    assert store.list_campaigns() == []


def test_invalid_campaign_named_relative_to_zip(store, tmp_path, campaign_dir, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    csv = sorted(campaign_dir.glob("*.csv"))[1]
    lines = csv.read_text().splitlines()
    lines[3] = lines[3].replace(",", ",oops", 1)
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(CampaignZipError, match=rf"^{csv.name} line 4 column gx: .* not a number"):
        import_campaign_zip(store, zip_dir(campaign_dir), tmp_path / "samples")
    assert list((tmp_path / "tmp").iterdir()) == []
    assert store.list_campaigns() == []
    with pytest.raises(CampaignZipError, match="not a zip file"):
        import_campaign_zip(store, b"PK\x03\x04 garbage", tmp_path / "samples")


def test_failed_store_removes_sample_files(store, tmp_path, campaign_dir):
    doc = (campaign_dir / "campaign.json").read_text()
    (campaign_dir / "campaign.json").write_text(doc.replace('"operator": "ann"', '"name": 5'))
    samples = tmp_path / "samples"
    with pytest.raises(ValueError, match="campaign.name"):
        import_campaign_zip(store, zip_dir(campaign_dir), samples)
    assert not any(samples.rglob("*.samples"))
    assert store.list_campaigns() == []


def test_rest_entry_points(store, campaign_dir):
    from benchd.campaign_zip import export_zip, import_zip

    cid = import_zip(store, zip_dir(campaign_dir), actor="bob")
    assert isinstance(cid, int) and store.get_campaign(cid).created_by == "bob"
    paths = [Path(d.sample_path) for d in store.list_datasets(cid)]
    assert all(p.is_relative_to(store.data_dir / "samples") and p.exists() for p in paths)
    exported, _ = read_campaign_zip(export_zip(store, cid))
    assert_same_campaign(exported, read_campaign(campaign_dir))
