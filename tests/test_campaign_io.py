"""Campaign directory contract: bit-exact round trip, strict validation, atomic writes."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from solver.campaign import TABLE1_NOISE, Campaign, Dataset
from solver.earth import Site
from solver.io.campaign import (
    FORMAT,
    CampaignError,
    read_campaign,
    write_campaign,
)
from solver.io.files import write_bytes_atomic
from solver.model import Calibration
from solver.plates import Plate

RATE = 100.0


def make_campaign(sample_kind: str, n_datasets: int = 3, seconds: float = 10.5, rate: float = RATE,
                  seed: int = 1) -> Campaign:
    """A small campaign of random samples (values chosen to stress float formatting)."""
    rng = np.random.default_rng(seed)
    plates = {"level": Plate("level", 0.0, 0.0, 0.0), "side": Plate("side", 90.0, 0.0, 12.5)}
    n = int(round(seconds * rate))
    scale = 1.0 / rate if sample_kind == "increment" else 1.0
    datasets = []
    for i in range(n_datasets):
        g = rng.normal(size=(n, 3)) * 1e-3 * scale
        a = (rng.normal(size=(n, 3)) + [0.0, 0.0, -9.8]) * scale
        g[0, 0] = 0.1 * scale  # classic non-representable decimal
        a[1, 1] = 5e-324  # subnormal
        datasets.append(Dataset(f"ds{i + 1:02d}", "level" if i % 2 == 0 else "side", sample_kind,
                                rate, g, a))
    cal = Calibration.nominal() + rng.normal(size=30) * 1e-4
    return Campaign("SN-1", "FOG-Q", Site(43.6, 1.44, 152.0), sample_kind, rate, plates,
                    TABLE1_NOISE, cal, tuple(datasets))


def leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_round_trip_is_bit_exact(tmp_path: Path, sample_kind: str) -> None:
    camp = make_campaign(sample_kind)
    out = write_campaign(tmp_path / "c", camp, extra_files={"truth.json": {"x": 1}})
    back = read_campaign(out)
    assert back.sample_kind == sample_kind and back.sample_rate_hz == RATE
    assert back.imu_serial == "SN-1" and back.imu_model == "FOG-Q"
    assert back.site == camp.site
    assert dict(back.plates) == dict(camp.plates)
    assert back.noise == camp.noise
    assert np.array_equal(back.initial_calibration.vector, camp.initial_calibration.vector)
    assert [d.name for d in back.datasets] == [f"ds{i:02d}.csv" for i in (1, 2, 3)]
    for a, b in zip(camp.datasets, back.datasets, strict=True):
        assert a.plate == b.plate and a.sample_kind == b.sample_kind
        assert np.array_equal(a.gyro, b.gyro) and np.array_equal(a.accel, b.accel)
        assert b.duration == pytest.approx(a.duration)
    assert json.loads((out / "truth.json").read_text()) == {"x": 1}
    assert leftovers(tmp_path) == []


def test_reread_and_rewrite_gives_identical_files(tmp_path: Path) -> None:
    first = write_campaign(tmp_path / "a", make_campaign("rate"))
    second = write_campaign(tmp_path / "b", read_campaign(first))
    for f in sorted(p.name for p in first.iterdir()):
        assert (first / f).read_bytes() == (second / f).read_bytes(), f


def test_refuses_non_empty_directory_unless_overwrite(tmp_path: Path) -> None:
    target = tmp_path / "c"
    target.mkdir()
    (target / "keep.txt").write_text("old")
    with pytest.raises(CampaignError, match="not empty"):
        write_campaign(target, make_campaign("rate"))
    assert (target / "keep.txt").read_text() == "old"
    assert leftovers(tmp_path) == []
    write_campaign(target, make_campaign("rate"), overwrite=True)
    assert not (target / "keep.txt").exists()
    assert len(read_campaign(target).datasets) == 3
    assert leftovers(tmp_path) == []


def test_empty_existing_directory_is_used(tmp_path: Path) -> None:
    (tmp_path / "c").mkdir()
    write_campaign(tmp_path / "c", make_campaign("increment"))
    assert read_campaign(tmp_path / "c").sample_kind == "increment"


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    # A JSON extra that cannot be serialized fails before anything is written; one that fails
    # half-way (a non-finite float) fails inside the temporary directory.
    with pytest.raises(CampaignError, match="truth.json"):
        write_campaign(tmp_path / "c", make_campaign("rate"), extra_files={"truth.json": {1j}})
    with pytest.raises(CampaignError, match="truth.json"):
        write_campaign(tmp_path / "c", make_campaign("rate"),
                       extra_files={"truth.json": {"x": float("nan")}})
    with pytest.raises(CampaignError, match="'..'"):
        write_campaign(tmp_path / "c", make_campaign("rate"), extra_files={"../x.json": "{}"})
    short = make_campaign("rate", seconds=5.0)
    with pytest.raises(CampaignError, match="at least 10 s"):
        write_campaign(tmp_path / "c", short)
    from dataclasses import replace

    from solver.campaign import NoiseModel

    with pytest.raises(CampaignError, match="ARW and VRW must be > 0"):
        write_campaign(tmp_path / "c", replace(make_campaign("rate"),
                                               noise=NoiseModel(0.0, 1e-3, 0.0)))
    assert list(tmp_path.iterdir()) == []


def test_write_bytes_atomic_replaces_and_cleans(tmp_path: Path) -> None:
    p = tmp_path / "r.json"
    write_bytes_atomic(p, b"one")
    write_bytes_atomic(p, b"two")
    assert p.read_bytes() == b"two"
    assert [q.name for q in tmp_path.iterdir()] == ["r.json"]


# --- bad input ----------------------------------------------------------------------------
@pytest.fixture()
def good(tmp_path: Path) -> Path:
    return write_campaign(tmp_path / "c", make_campaign("rate", n_datasets=2))


def edit_json(root: Path, fn) -> None:
    p = root / "campaign.json"
    doc = json.loads(p.read_text())
    fn(doc)
    p.write_text(json.dumps(doc))


def edit_csv(root: Path, name: str, fn) -> None:
    p = root / name
    lines = p.read_text().splitlines()
    fn(lines)
    p.write_text("\n".join(lines) + "\n")


def expect_error(root: Path, *fragments: str) -> str:
    with pytest.raises(CampaignError) as info:
        read_campaign(root)
    msg = str(info.value)
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return msg


def test_missing_column(good: Path) -> None:
    edit_csv(good, "ds02.csv", lambda L: L.__setitem__(7, L[7].rsplit(",", 1)[0]))
    expect_error(good, "ds02.csv line 8", "6 values", "missing")


def test_extra_column(good: Path) -> None:
    edit_csv(good, "ds01.csv", lambda L: L.__setitem__(3, L[3] + ",1.0"))
    expect_error(good, "ds01.csv line 4", "8 values", "extra")


def test_header_missing_and_extra_columns(good: Path) -> None:
    edit_csv(good, "ds01.csv", lambda L: L.__setitem__(0, "t,gx,gy,gz,ax,ay"))
    expect_error(good, "ds01.csv line 1", "missing ['az']")
    edit_csv(good, "ds01.csv", lambda L: L.__setitem__(0, "t,gx,gy,gz,ax,ay,az,temp"))
    expect_error(good, "ds01.csv line 1", "extra ['temp']")


def test_non_number_cell(good: Path) -> None:
    edit_csv(good, "ds01.csv", lambda L: L.__setitem__(10, L[10].replace(",", ",x", 1)))
    expect_error(good, "ds01.csv line 11 column gx", "is not a number")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_nan_inf(good: Path, bad: str) -> None:
    def fn(L: list[str]) -> None:
        c = L[20].split(",")
        c[4] = bad
        L[20] = ",".join(c)

    edit_csv(good, "ds02.csv", fn)
    expect_error(good, "ds02.csv line 21 column ax", "not finite")


def test_non_monotonic_time(good: Path) -> None:
    edit_csv(good, "ds01.csv", lambda L: L.__setitem__(50, L[48]))
    expect_error(good, "ds01.csv line 51 column t", "does not increase")


def test_uneven_time(good: Path) -> None:
    def fn(L: list[str]) -> None:
        c = L[100].split(",")
        c[0] = repr(float(c[0]) + 0.003)  # 0.3 h late, still increasing
        L[100] = ",".join(c)

    edit_csv(good, "ds01.csv", fn)
    expect_error(good, "ds01.csv line 101 column t", "uniform")


def test_small_time_jitter_is_accepted(good: Path) -> None:
    def fn(L: list[str]) -> None:
        for k in range(1, len(L), 7):
            c = L[k].split(",")
            c[0] = repr(float(c[0]) + 0.002 / RATE)  # 0.2% of h
            L[k] = ",".join(c)

    edit_csv(good, "ds01.csv", fn)
    assert len(read_campaign(good).datasets) == 2


def test_wrong_sample_rate(good: Path) -> None:
    edit_json(good, lambda d: d.__setitem__("sample_rate_hz", 101.0))
    expect_error(good, "ds01.csv column t", "sample_rate_hz is 101.0", "Hz apart")


def test_first_time_rate_and_increment(tmp_path: Path) -> None:
    inc = write_campaign(tmp_path / "inc", make_campaign("increment", n_datasets=1))
    first = (inc / "ds01.csv").read_text().splitlines()[1].split(",")[0]
    assert float(first) == 1.0 / RATE
    edit_json(inc, lambda d: d.__setitem__("sample_kind", "rate"))
    expect_error(inc, "ds01.csv line 2 column t", "first t must be 0.0")
    rate = write_campaign(tmp_path / "rate", make_campaign("rate", n_datasets=1))
    edit_json(rate, lambda d: d.__setitem__("sample_kind", "increment"))
    expect_error(rate, "ds01.csv line 2 column t", "first t must be 0.01")


def test_unknown_plate(good: Path) -> None:
    edit_json(good, lambda d: d["datasets"][1].__setitem__("plate", "nose"))
    expect_error(good, "datasets[1].plate", "'nose'", "['level', 'side']")


def test_dataset_too_short(good: Path) -> None:
    edit_csv(good, "ds02.csv", lambda L: L.__delitem__(slice(900, None)))
    expect_error(good, "ds02.csv", "lasts 8.98 s", "at least 10 s")


def test_wrong_format_tag(good: Path) -> None:
    edit_json(good, lambda d: d.__setitem__("format", "benchd-campaign/2"))
    expect_error(good, "campaign.json.format", FORMAT, "benchd-campaign/2")


@pytest.mark.parametrize(
    ("path", "value", "fragment"),
    [
        (("sample_rate_hz",), "100", "sample_rate_hz: expected a number"),
        (("sample_rate_hz",), -5.0, "sample_rate_hz: must be > 0"),
        (("sample_kind",), "delta", "sample_kind: expected one of ['rate', 'increment']"),
        (("site", "latitude_deg"), True, "site.latitude_deg: expected a number"),
        (("site", "latitude_deg"), 95.0, "within [-90, 90]"),
        (("imu", "serial"), 17, "imu.serial: expected a string"),
        (("plates", "side", "yaw_deg"), None, "plates.side.yaw_deg: expected a number"),
        (("noise", "arw_deg_per_sqrt_h"), -0.1, "noise.arw_deg_per_sqrt_h: must be > 0"),
        (("noise", "vrw_m_per_s_per_sqrt_h"), 0.0, "noise.vrw_m_per_s_per_sqrt_h: must be > 0"),
        (("noise", "plate_repeatability_arcsec"), -1, "plate_repeatability_arcsec: must be >= 0"),
        (("initial_calibration", "gyro", "bias"), [0, 0], "initial_calibration.gyro.bias"),
        (("datasets",), [], "datasets: expected a non-empty list"),
        (("datasets", 0, "file"), 3, "datasets[0].file: expected a string"),
    ],
)
def test_wrong_types_name_the_field(good: Path, path: tuple, value: object,
                                    fragment: str) -> None:
    def fn(d: dict) -> None:
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    edit_json(good, fn)
    expect_error(good, "campaign.json", fragment)


def test_missing_field(good: Path) -> None:
    edit_json(good, lambda d: d["noise"].pop("vrw_m_per_s_per_sqrt_h"))
    expect_error(good, "noise.vrw_m_per_s_per_sqrt_h: missing")


def test_invalid_json_names_line(good: Path) -> None:
    p = good / "campaign.json"
    p.write_text(p.read_text().replace('"imu"', '"imu" :: ', 1))
    expect_error(good, "campaign.json line", "invalid JSON")


def test_missing_files(good: Path, tmp_path: Path) -> None:
    (good / "ds02.csv").unlink()
    expect_error(good, "ds02.csv: file not found")
    (good / "campaign.json").unlink()
    expect_error(good, "campaign.json: file not found")
    with pytest.raises(CampaignError, match="no such directory"):
        read_campaign(tmp_path / "nowhere")


@pytest.mark.parametrize("name", ["../ds01.csv", "/etc/passwd", "sub/../../x.csv", "a\\b.csv"])
def test_files_outside_directory(good: Path, name: str) -> None:
    edit_json(good, lambda d: d["datasets"][0].__setitem__("file", name))
    expect_error(good, "datasets[0].file", repr(name))


def test_symlink_escape(good: Path, tmp_path: Path) -> None:
    outside = tmp_path / "outside.csv"
    outside.write_bytes((good / "ds01.csv").read_bytes())
    os.symlink(outside, good / "link.csv")
    edit_json(good, lambda d: d["datasets"][0].__setitem__("file", "link.csv"))
    expect_error(good, "outside the campaign directory")


def test_duplicate_files(good: Path) -> None:
    edit_json(good, lambda d: d["datasets"][1].__setitem__("file", "./ds01.csv"))
    expect_error(good, "datasets[1].file", "already used by datasets[0]")


def test_empty_dataset(good: Path) -> None:
    (good / "ds01.csv").write_text("t,gx,gy,gz,ax,ay,az\n")
    expect_error(good, "ds01.csv: no samples")


def test_unknown_keys_are_an_allowed_extension(good: Path) -> None:
    edit_json(good, lambda d: d.update(operator="A. N. Other", bench={"table": 2}))
    assert len(read_campaign(good).datasets) == 2


def test_reading_1khz_30_datasets_is_fast(tmp_path: Path) -> None:
    # One 56 s dataset at 1 kHz written once, then listed 30 times (copies), as a campaign.
    n = 56_000
    camp = make_campaign("rate", n_datasets=1, seconds=n / 1000.0, rate=1000.0)
    out = write_campaign(tmp_path / "big", camp)
    names = [f"ds{i:02d}.csv" for i in range(1, 31)]
    for name in names[1:]:
        (out / name).write_bytes((out / "ds01.csv").read_bytes())
    edit_json(out, lambda d: d.__setitem__("datasets",
                                           [{"file": f, "plate": "level"} for f in names]))
    # CPU time, not wall time: other jobs share this machine (measured ~3.5 s alone).
    t0 = time.process_time()
    back = read_campaign(out)
    elapsed = time.process_time() - t0
    assert len(back.datasets) == 30 and back.datasets[-1].n == n
    assert np.array_equal(back.datasets[29].gyro, camp.datasets[0].gyro)
    assert elapsed < 8.0, f"reading took {elapsed:.2f} s of CPU"


def test_any_finite_float64_round_trips_bit_exact(tmp_path_factory: pytest.TempPathFactory
                                                  ) -> None:
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from hypothesis.extra.numpy import arrays

    base = make_campaign("increment", n_datasets=1)
    finite = st.floats(allow_nan=False, allow_infinity=False, width=64)

    @settings(max_examples=25, deadline=None)
    @given(arrays(np.float64, (8, 6), elements=finite))
    def check(block: np.ndarray) -> None:
        ds = base.datasets[0]
        g, a = ds.gyro.copy(), ds.accel.copy()
        g[:8], a[:8] = block[:, :3], block[:, 3:]
        camp = Campaign(base.imu_serial, base.imu_model, base.site, base.sample_kind,
                        base.sample_rate_hz, base.plates, base.noise, base.initial_calibration,
                        (Dataset("ds01", ds.plate, ds.sample_kind, ds.rate_hz, g, a),))
        out = write_campaign(tmp_path_factory.mktemp("h") / "c", camp)
        back = read_campaign(out).datasets[0]
        # Bit-exact, including the sign of zero.
        assert np.array_equal(back.gyro.view(np.int64), g.view(np.int64))
        assert np.array_equal(back.accel.view(np.int64), a.view(np.int64))

    check()
