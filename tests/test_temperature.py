"""Temperature kept: the optional temp_c column, sample files, the simulator and the result's
temperature conditions (per-dataset mean/min/max/slope, span warning)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from benchd.samplefile import (
    SampleWriter,
    read_samples,
    records_from_dataset,
    to_csv_bytes,
    to_dataset,
)
from drivers.frames import SAMPLE_DTYPE
from drivers.sim.imu import SimulatedImu
from solver.estimator import SolveOptions, solve
from solver.io.campaign import CampaignError, read_campaign, write_campaign
from solver.io.result import result_to_dict
from solver.simulator import simulate_campaign
from solver.temperature import dataset_conditions, temperature_section


@pytest.fixture(scope="module")
def sim():
    return simulate_campaign(seed=3, rate_hz=20.0)


def _two(campaign):
    return dataclasses.replace(campaign, datasets=campaign.datasets[:2])


def _with_ramps(campaign, start_c=30.0, step_c=0.1, ramp_c_per_h=3.6):
    out = []
    for i, ds in enumerate(campaign.datasets):
        tc = start_c + i * step_c + ramp_c_per_h * ds.times() / 3600.0
        out.append(dataclasses.replace(ds, temperature=tc))
    return dataclasses.replace(campaign, datasets=tuple(out))


def test_campaign_without_temperature_reads_and_writes_as_before(tmp_path, sim):
    root = write_campaign(tmp_path / "plain", _two(sim.campaign))
    first = (root / "ds01.csv").read_text().splitlines()[0]
    assert first == "t,gx,gy,gz,ax,ay,az"
    back = read_campaign(root)
    assert all(ds.temperature is None for ds in back.datasets)
    np.testing.assert_array_equal(back.datasets[0].gyro, sim.campaign.datasets[0].gyro)


def test_temp_c_column_round_trips_bit_exact(tmp_path, sim):
    camp = _with_ramps(_two(sim.campaign))
    root = write_campaign(tmp_path / "warm", camp)
    assert (root / "ds01.csv").read_text().splitlines()[0] == "t,gx,gy,gz,ax,ay,az,temp_c"
    back = read_campaign(root)
    for a, b in zip(camp.datasets, back.datasets, strict=True):
        np.testing.assert_array_equal(a.temperature, b.temperature)
        np.testing.assert_array_equal(a.accel, b.accel)


@pytest.mark.parametrize("header,row_edit,match", [
    ("t,gx,gy,gz,ax,ay,az,temp", None, "extra \\['temp'\\]"),
    ("t,gx,gy,gz,ax,ay,az,temp_c", lambda r: r.rsplit(",", 1)[0] + ",nan", "column temp_c"),
    ("t,gx,gy,gz,ax,ay,az,temp_c", lambda r: r.rsplit(",", 1)[0], "7 values, expected 8"),
])
def test_bad_temperature_columns_name_the_column(tmp_path, sim, header, row_edit, match):
    root = write_campaign(tmp_path / "c", _with_ramps(_two(sim.campaign)))
    p = root / "ds02.csv"
    lines = p.read_text().splitlines()
    lines[0] = header
    if row_edit is not None:
        lines[5] = row_edit(lines[5])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(CampaignError, match=match) as ei:
        read_campaign(root)
    assert "ds02.csv" in str(ei.value)


def test_conditions_of_a_ramp():
    imu = SimulatedImu(rate_hz=50.0, temperature_c=25.0, temperature_ramp_c_per_h=6.0)
    k = np.arange(50 * 600)  # 10 min
    tc = imu.temperature_at(k)
    ds = dataclasses.replace(
        simulate_campaign(seed=1, rate_hz=20.0).campaign.datasets[0], name="ramp.csv")
    ds = dataclasses.replace(ds, temperature=np.interp(ds.times(), k / 50.0, tc))
    row = dataset_conditions(ds)
    assert row.file == "ramp.csv"
    assert row.slope_c_per_h == pytest.approx(6.0, rel=1e-9)
    assert row.min_c == pytest.approx(25.0, abs=1e-9)
    assert row.max_c == pytest.approx(25.0 + 6.0 * ds.times()[-1] / 3600.0, rel=1e-12)
    assert row.mean_c == pytest.approx((row.min_c + row.max_c) / 2, rel=1e-9)


def test_span_warning_default_and_configurable(sim):
    camp = _with_ramps(sim.campaign, step_c=0.1, ramp_c_per_h=0.0)  # 30 datasets: 2.9 C span
    sec = temperature_section(camp.datasets)
    assert sec.span_c == pytest.approx(0.1 * (len(camp.datasets) - 1))
    assert sec.max_span_c == 2.0 and len(sec.warnings) == 1
    assert "spans 2.90 deg C" in sec.warnings[0]
    assert temperature_section(camp.datasets, max_span_c=5.0).warnings == ()
    assert temperature_section(sim.campaign.datasets) is None  # no temperatures: no section


def test_result_carries_the_temperature_section(sim):
    camp = _with_ramps(sim.campaign, step_c=0.1)
    res = solve(camp, SolveOptions(validation=False))
    doc = json.loads(json.dumps(result_to_dict(res)))
    t = doc["temperature"]
    assert [r["file"] for r in t["per_dataset"]] == [ds.name for ds in camp.datasets]
    assert set(t["per_dataset"][0]) == {"file", "mean_c", "min_c", "max_c", "slope_c_per_h"}
    assert t["per_dataset"][0]["slope_c_per_h"] == pytest.approx(3.6, rel=1e-9)
    assert t["span_c"] > 2.0 and t["warnings"]
    plain = result_to_dict(solve(sim.campaign, SolveOptions(validation=False)))
    assert "temperature" not in plain
    wide = solve(camp, SolveOptions(max_temperature_span_c=10.0, validation=False))
    assert result_to_dict(wide)["temperature"]["warnings"] == []
    # The span is said among the verdict's reasons (informational: the verdict stays ok) ...
    spans = [r for r in doc["quality"]["reasons"] if r.startswith("temperature spans")]
    assert len(spans) == 1 and "limit 2 deg C" in spans[0]
    assert doc["quality"]["verdict"] == res.quality.verdict
    # ... and not when the limit is wider than the span.
    assert not [r for r in wide.quality.reasons if r.startswith("temperature spans")]


def test_sample_file_keeps_temperature_into_the_csv(tmp_path, sim):
    ds = _with_ramps(sim.campaign).datasets[0]
    rec = records_from_dataset(ds)
    assert rec.dtype == SAMPLE_DTYPE
    path = tmp_path / "ds.bsmp"
    with SampleWriter(path, {"sample_kind": ds.sample_kind, "sample_rate_hz": ds.rate_hz}) as w:
        w.append(rec)
    back = to_dataset(read_samples(path), "ds01.csv", ds.plate)
    np.testing.assert_array_equal(back.temperature, ds.temperature)
    text = to_csv_bytes(read_samples(path), "ds01.csv", ds.plate).decode()
    assert text.splitlines()[0].endswith(",temp_c")
    # a file whose samples carry no temperature exports the plain CSV
    plain = records_from_dataset(sim.campaign.datasets[0])
    p2 = tmp_path / "plain.bsmp"
    with SampleWriter(p2, {"sample_kind": ds.sample_kind, "sample_rate_hz": ds.rate_hz}) as w:
        w.append(plain)
    assert to_csv_bytes(read_samples(p2)).decode().splitlines()[0] == "t,gx,gy,gz,ax,ay,az"


def test_binary_copy_keeps_temperature(tmp_path, sim):
    camp = _with_ramps(_two(sim.campaign))
    root = write_campaign(tmp_path / "bin", camp, binary=True)
    assert (root / "ds01.npy").exists()
    arr = np.load(root / "ds01.npy")
    assert arr.dtype.names[-1] == "temp_c"
    back = read_campaign(root)
    np.testing.assert_array_equal(back.datasets[1].temperature, camp.datasets[1].temperature)
