"""Binary dataset copies (``.npy`` beside each CSV): written by write_campaign(binary=True),
`benchd simulate --binary` and the daemon's zip export; read instead of the CSV only while
the CSV is unchanged; bad copies give errors naming the file and field."""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from benchd.campaign_zip import export_campaign_zip, import_campaign_zip, read_campaign_zip
from benchd.storage import Storage
from solver.campaign import TABLE1_NOISE, Campaign, Dataset
from solver.earth import Site
from solver.io.campaign import CampaignError, read_campaign, write_campaign
from solver.model import Calibration
from solver.plates import Plate

RATE = 100.0
N = 1050


def campaign(sample_kind: str = "rate", n_datasets: int = 2) -> Campaign:
    rng = np.random.default_rng(5)
    scale = 1.0 / RATE if sample_kind == "increment" else 1.0
    ds = tuple(
        Dataset(f"ds{i + 1:02d}.csv", "level", sample_kind, RATE,
                rng.normal(size=(N, 3)) * 1e-3 * scale,
                (rng.normal(size=(N, 3)) + [0.0, 0.0, -9.8]) * scale)
        for i in range(n_datasets)
    )
    return Campaign("S1", "m", Site(45.0, 7.0, 200.0), sample_kind, RATE,
                    {"level": Plate("level", 0.0, 0.0, 0.0)}, TABLE1_NOISE,
                    Calibration.nominal(), ds)


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def edit_doc(root: Path, fn) -> None:
    doc = json.loads((root / "campaign.json").read_text())
    fn(doc)
    (root / "campaign.json").write_text(json.dumps(doc))


def same(a: Campaign, b: Campaign) -> None:
    for x, y in zip(a.datasets, b.datasets, strict=True):
        assert x.n == y.n
        assert np.array_equal(x.gyro.view(np.int64), y.gyro.view(np.int64))
        assert np.array_equal(x.accel.view(np.int64), y.accel.view(np.int64))


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_binary_copies_round_trip_bit_exact(tmp_path: Path, sample_kind: str) -> None:
    camp = campaign(sample_kind)
    root = write_campaign(tmp_path / "c", camp, binary=True)
    doc = json.loads((root / "campaign.json").read_text())
    for e in doc["datasets"]:
        b = e["binary"]
        assert b["file"] == e["file"].replace(".csv", ".npy")
        assert b["sha256"] == sha(root / b["file"]) and b["csv_sha256"] == sha(root / e["file"])
        arr = np.load(root / b["file"], allow_pickle=False)
        assert arr.dtype.names == ("t", "gx", "gy", "gz", "ax", "ay", "az")
    same(read_campaign(root), camp)
    # Without binaries the directory is the plain contract, read the same.
    plain = write_campaign(tmp_path / "p", camp)
    assert not list(plain.glob("*.npy"))
    assert "binary" not in json.loads((plain / "campaign.json").read_text())["datasets"][0]
    same(read_campaign(plain), camp)


def test_binary_is_what_is_read_while_the_csv_is_unchanged(tmp_path: Path) -> None:
    root = write_campaign(tmp_path / "c", campaign(), binary=True)
    npy = root / "ds01.npy"
    arr = np.load(npy)
    arr["gx"][7] = 0.125  # a value the CSV does not hold
    np.save(npy, arr)
    edit_doc(root, lambda d: d["datasets"][0]["binary"].__setitem__("sha256", sha(npy)))
    assert read_campaign(root).datasets[0].gyro[7, 0] == 0.125  # read from the .npy
    # A tool that knows nothing of binaries edits the CSV: the CSV is read, as edited.
    lines = (root / "ds01.csv").read_text().splitlines()
    c = lines[8].split(",")
    c[1] = "0.25"
    lines[8] = ",".join(c)
    (root / "ds01.csv").write_text("\n".join(lines) + "\n")
    assert read_campaign(root).datasets[0].gyro[7, 0] == 0.25


def test_damaged_or_missing_binary_is_named(tmp_path: Path) -> None:
    root = write_campaign(tmp_path / "c", campaign(), binary=True)
    raw = bytearray((root / "ds02.npy").read_bytes())
    raw[-1] ^= 1
    (root / "ds02.npy").write_bytes(bytes(raw))
    with pytest.raises(CampaignError, match=r"ds02\.npy: sha256 .* does not match"):
        read_campaign(root)
    (root / "ds02.npy").unlink()
    with pytest.raises(CampaignError, match=r"ds02\.npy: file not found"):
        read_campaign(root)


def test_wrong_fields_in_binary_are_named(tmp_path: Path) -> None:
    root = write_campaign(tmp_path / "c", campaign(), binary=True)
    npy = root / "ds01.npy"
    np.save(npy, np.zeros((N, 7)))  # a plain 2-D array: no column names
    edit_doc(root, lambda d: d["datasets"][0]["binary"].__setitem__("sha256", sha(npy)))
    with pytest.raises(CampaignError, match=r"ds01\.npy: expected a 1-D structured array "
                                            r"with fields \['t', 'gx'"):
        read_campaign(root)
    arr = np.zeros(N, dtype=[(c, ">f8") for c in ("t", "gx", "gy", "gz", "ax", "ay", "az")])
    np.save(npy, arr)
    edit_doc(root, lambda d: d["datasets"][0]["binary"].__setitem__("sha256", sha(npy)))
    with pytest.raises(CampaignError, match=r"ds01\.npy: fields .* little-endian float64"):
        read_campaign(root)


@pytest.mark.parametrize(
    ("binary", "match"),
    [
        ("ds01.npy", r"datasets\[0\]\.binary: expected an object"),
        ({"file": "ds01.bin", "sha256": "0" * 64, "csv_sha256": "0" * 64}, r"must end with"),
        ({"file": "../x.npy", "sha256": "0" * 64, "csv_sha256": "0" * 64}, r"'\.\.'"),
        ({"file": "ds02.npy", "sha256": "0" * 64, "csv_sha256": "0" * 64}, r"already used"),
        ({"file": "ds01.npy", "sha256": "xyz", "csv_sha256": "0" * 64},
         r"binary\.sha256: expected 64 lowercase hex"),
        ({"file": "ds01.npy", "sha256": "0" * 64}, r"binary\.csv_sha256: expected 64"),
    ],
)
def test_bad_binary_entry_names_the_field(tmp_path: Path, binary, match: str) -> None:
    root = write_campaign(tmp_path / "c", campaign(), binary=True)
    edit_doc(root, lambda d: d["datasets"][0].__setitem__("binary", binary))
    with pytest.raises(CampaignError, match=match):
        read_campaign(root)


def test_bad_value_in_binary_names_the_csv_line(tmp_path: Path) -> None:
    """The same NaN in CSV and binary (both hashes consistent): the error names the CSV's
    line and column, as without the binary."""
    root = write_campaign(tmp_path / "c", campaign(), binary=True)
    lines = (root / "ds01.csv").read_text().splitlines()
    c = lines[20].split(",")
    c[5] = "nan"
    lines[20] = ",".join(c)
    (root / "ds01.csv").write_text("\n".join(lines) + "\n")
    npy = root / "ds01.npy"
    arr = np.load(npy)
    arr["ay"][19] = np.nan
    np.save(npy, arr)

    def fix(d: dict) -> None:
        d["datasets"][0]["binary"].update(sha256=sha(npy), csv_sha256=sha(root / "ds01.csv"))

    edit_doc(root, fix)
    with pytest.raises(CampaignError, match=r"ds01\.csv line 21 column ay: nan is not finite"):
        read_campaign(root)


def test_simulate_binary_cli(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    p = subprocess.run([sys.executable, "-m", "benchd.cli", "simulate", "--out", str(out),
                        "--rate", "20", "--binary", "--seed", "2"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert ".npy copies" in p.stderr
    doc = json.loads((out / "campaign.json").read_text())
    assert all((out / e["binary"]["file"]).is_file() for e in doc["datasets"])
    fast = read_campaign(out)
    for e in doc["datasets"]:  # without binaries: the very same samples from the CSVs
        del e["binary"]
    (out / "campaign.json").write_text(json.dumps(doc))
    same(fast, read_campaign(out))


def test_daemon_export_carries_binaries(tmp_path: Path) -> None:
    camp = campaign(n_datasets=2)
    src = write_campaign(tmp_path / "src", camp)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for f in sorted(src.iterdir()):
            zf.write(f, f.name)
    store = Storage(data_dir=tmp_path / "var")
    try:
        cid = import_campaign_zip(store, buf.getvalue(), tmp_path / "samples").id
        out = export_campaign_zip(store, cid)
    finally:
        store.close()
    with zipfile.ZipFile(io.BytesIO(out)) as zf:
        names = zf.namelist()
        doc = json.loads(zf.read("campaign.json"))
    npys = [e["binary"]["file"] for e in doc["datasets"]]
    assert len(npys) == 2 and all(n in names for n in npys)
    exported, _ = read_campaign_zip(out)
    same(exported, camp)
