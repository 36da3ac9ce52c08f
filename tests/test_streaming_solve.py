"""Issue 15: the solve streams its datasets (O(one dataset) memory) and runs them in worker
processes (`benchd solve --jobs N`); both give the same result as the in-memory solve."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import BENCHD

from solver.estimator import SolveOptions, solve
from solver.io.campaign import read_campaign, write_campaign
from solver.io.stream import StreamedDatasets, open_campaign
from solver.io.workers import ProcessPool
from solver.simulator import simulate_campaign

RSS_BOUND_MB = 300.0


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("stream") / "camp"
    sc = simulate_campaign(plan="standard", seed=11, rate_hz=20.0, sample_kind="increment")
    write_campaign(root, sc.campaign)
    return root


def _same(a, b) -> None:
    np.testing.assert_array_equal(a.calibration.vector, b.calibration.vector)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert a.iterations == b.iterations and a.chi2_dof == b.chi2_dof
    assert [r.file for r in a.residuals_after] == [r.file for r in b.residuals_after]
    for x, y in zip(a.residuals_after, b.residuals_after, strict=True):
        np.testing.assert_array_equal(x.velocity_m_s, y.velocity_m_s)


def test_streamed_campaign_solves_like_the_in_memory_one(campaign_dir: Path,
                                                        tmp_path: Path) -> None:
    eager = read_campaign(campaign_dir)
    lazy = open_campaign(campaign_dir, spill_dir=tmp_path)
    assert isinstance(lazy.datasets, StreamedDatasets)
    assert not list(tmp_path.iterdir())  # nothing read yet
    assert lazy.datasets.names == tuple(d.name for d in eager.datasets)
    r_eager, r_lazy = solve(eager), solve(lazy)
    _same(r_eager, r_lazy)
    assert r_eager.converged and r_eager.verdict == "ok"
    # Each dataset was checked once and spilled; later reads are the same numbers.
    assert len(list(tmp_path.glob("*.npy"))) == len(eager.datasets)
    np.testing.assert_array_equal(lazy.datasets[3].gyro, eager.datasets[3].gyro)
    np.testing.assert_array_equal(lazy.datasets[-1].accel, eager.datasets[-1].accel)
    with pytest.raises(IndexError):
        lazy.datasets[len(eager.datasets)]


@pytest.mark.parametrize("velocity_only", [False, True])
def test_worker_processes_give_the_serial_result(campaign_dir: Path, tmp_path: Path,
                                                 velocity_only: bool) -> None:
    camp = open_campaign(campaign_dir, spill_dir=tmp_path)
    opts = SolveOptions(velocity_only=velocity_only)
    serial = solve(camp, opts)
    # forkserver: the test session may run other threads (a fork would copy their locks).
    with ProcessPool(camp, 2, start_method="forkserver") as pool:
        parallel = solve(camp, opts, pool=pool)
        pids = set(pool.map(_pid, range(4)))
    _same(serial, parallel)
    assert serial.velocity_only is velocity_only
    assert os.getpid() not in pids  # the work really ran in other processes


def _pid(index, ds, plate, site) -> int:
    return os.getpid()


def test_bad_dataset_in_a_worker_is_a_clear_error(campaign_dir: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(campaign_dir, bad)
    lines = (bad / "ds02.csv").read_text().splitlines()
    lines[10] = lines[10].replace(",", ",x", 1)
    (bad / "ds02.csv").write_text("\n".join(lines) + "\n")
    camp = open_campaign(bad)
    with ProcessPool(camp, 2, start_method="forkserver") as pool, \
            pytest.raises(ValueError, match=r"ds02.csv line 11"):
        solve(camp, pool=pool)


def test_cli_jobs_2_writes_the_jobs_1_result(campaign_dir: Path, tmp_path: Path) -> None:
    docs = []
    for jobs in ("1", "2"):
        out = tmp_path / f"r{jobs}.json"
        p = subprocess.run([str(BENCHD), "solve", str(campaign_dir), "--out", str(out),
                            "--quiet", "--jobs", jobs], capture_output=True, text=True,
                           timeout=600)
        assert p.returncode == 0, p.stderr
        doc = json.loads(out.read_text())
        doc.pop("software")
        docs.append(doc)
    assert docs[0] == docs[1]
    p = subprocess.run([str(BENCHD), "solve", str(campaign_dir), "--out",
                        str(tmp_path / "r.json"), "--jobs", "0"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and "--jobs" in p.stderr and "integer >= 1" in p.stderr
    assert not (tmp_path / "r.json").exists()


# Runs the command and prints its exit code and the peak RSS (KiB) of it and its reaped
# descendants.  Through this small helper, because Linux charges a child the RSS of the
# process it was forked from until it execs: a child of the (large) test process would
# report the test's own memory.
_MEASURE = ("import resource, subprocess, sys; "
            "p = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, "
            "stderr=subprocess.PIPE, text=True); "
            "sys.stderr.write(p.stderr); "
            "print(p.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")


def _solve_peak_rss_mb(directory: Path, out: Path, jobs: int) -> float:
    """Peak resident memory of a `benchd solve` process and its workers, by the OS."""
    p = subprocess.run([sys.executable, "-c", _MEASURE, str(BENCHD), "solve", str(directory),
                        "--out", str(out), "--quiet", "--jobs", str(jobs)],
                       capture_output=True, text=True, timeout=1200)
    assert p.returncode == 0, p.stderr
    rc, kib = (int(x) for x in p.stdout.split())
    assert rc in (0, 3), p.stderr  # 3: a verdict other than ok (a partial plan)
    assert out.exists()
    return kib / 1024.0


@pytest.mark.slow
def test_2khz_campaign_solves_within_300_mb(tmp_path: Path) -> None:
    """The solve process's peak RSS (measured by the OS, reading the files included) stays
    under the bound at 2 kHz, and does not grow with the number of datasets."""
    from solver.navkernel import navigate_kernel  # noqa: F401 - compiled once, cached

    sc = simulate_campaign(plan="standard", seed=1, rate_hz=2000.0, sample_kind="increment",
                           max_datasets=12)
    full, few = tmp_path / "full", tmp_path / "few"
    write_campaign(full, sc.campaign)
    write_campaign(few, replace(sc.campaign, datasets=sc.campaign.datasets[:3]))
    del sc
    csv_mb = sum(f.stat().st_size for f in full.glob("*.csv")) / 1e6
    assert csv_mb > RSS_BOUND_MB / 2  # the campaign's files: many datasets, not one
    peak_full = _solve_peak_rss_mb(full, tmp_path / "r_full.json", 1)
    peak_few = _solve_peak_rss_mb(few, tmp_path / "r_few.json", 1)
    peak_jobs = _solve_peak_rss_mb(full, tmp_path / "r_jobs.json", 2)
    assert peak_full <= RSS_BOUND_MB, peak_full
    assert peak_jobs <= RSS_BOUND_MB, peak_jobs
    # O(one dataset): four times the datasets cost at most a dataset's worth more.
    assert peak_full - peak_few <= 25.0, (peak_full, peak_few)
