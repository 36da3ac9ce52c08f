"""Solve jobs in worker processes: progress, result, failure, cancel (queued and running),
and the real solve worker on sealed sample files (checksums verified)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from benchd.jobs import JobManager, solve_campaign_job
from benchd.samplefile import SampleWriter, records_from_dataset
from benchd.solve_spec import SolveSpec


def slow_job(n: int, dt: float, progress) -> dict:
    for i in range(n):
        progress(i / n, f"step {i}")
        time.sleep(dt)
    return {"n": n}


def silent_job(pid_file: str, progress) -> None:
    """Computes for a long time without a progress report (as a solve between two)."""
    import os
    from pathlib import Path

    Path(pid_file).write_text(str(os.getpid()))
    time.sleep(600)


def failing_job(progress) -> None:
    raise ValueError("dataset 3: bad input")


@pytest.fixture
def manager():
    updates = []
    m = JobManager(1, on_update=updates.append, progress_interval_s=0.0)
    m.updates = updates
    yield m
    m.shutdown()


def test_done_with_progress_and_failed_with_reason(manager):
    manager.submit("a", slow_job, 5, 0.02)
    manager.submit("b", failing_job)
    a = manager.wait("a", 30)
    b = manager.wait("b", 30)
    assert a.status == "done" and a.result == {"n": 5} and a.progress == 1.0
    assert b.status == "failed" and "dataset 3: bad input" in b.error
    progress = [u.progress for u in manager.updates if u.id == "a" and u.status == "running"]
    assert progress == sorted(progress) and max(progress) >= 0.8
    statuses = [u.status for u in manager.updates if u.id == "a"]
    assert statuses[0] == "queued" and statuses[-1] == "done"


def test_cancel_queued_and_running(manager):
    manager.submit("long", slow_job, 1000, 0.01)
    manager.submit("next", slow_job, 1, 0.0)
    deadline = time.monotonic() + 20
    while manager.get("long").progress < 0.01 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert manager.get("next").status == "queued"
    assert manager.cancel("next").status == "cancelled"
    st = manager.cancel("long")
    assert st.status == "cancelled"
    with pytest.raises(ValueError, match="cancelled"):
        manager.cancel("long")
    with pytest.raises(KeyError):
        manager.cancel("nope")
    # The pool is free again after a terminate.
    manager.submit("after", slow_job, 2, 0.0)
    assert manager.wait("after", 30).status == "done"


def _write_sealed(tmp_path, sim):
    entries = []
    for i, ds in enumerate(sim.campaign.datasets):
        path = tmp_path / f"ds{i}.bsmp"
        w = SampleWriter(path, {"sample_kind": ds.sample_kind, "sample_rate_hz": ds.rate_hz})
        w.append(records_from_dataset(ds))
        info = w.seal()
        entries.append({"id": i + 1, "file": ds.name, "plate": ds.plate, "path": str(path),
                        "sha256": info.sha256})
    return entries


def _campaign_fields(c):
    from solver.io.campaign import campaign_to_dict

    doc = campaign_to_dict(c, [ds.name for ds in c.datasets])
    doc.pop("datasets")
    return doc


def test_solve_worker_recovers_truth_and_refuses_a_changed_file(tmp_path, manager):
    from solver.simulator import simulate_campaign

    sim = simulate_campaign(seed=3, rate_hz=100.0)
    entries = _write_sealed(tmp_path, sim)
    spec = SolveSpec.from_json({
        "campaign": _campaign_fields(sim.campaign), "datasets": entries,
        "options": {"mode": "gauss-newton", "velocity_only": False},
        "software": {"name": "benchd", "version": "test"}})
    manager.submit("s", solve_campaign_job, spec)
    st = manager.wait("s", 300)
    assert st.status == "done", st.error
    from benchd.certificate import cal_vector

    est, sig = cal_vector(st.result["calibration"]), cal_vector(st.result["sigma"])
    z = (est - sim.truth.vector) / sig
    assert np.all(np.abs(z) < 4.0), z
    assert [x["sha256"] for x in st.result["inputs"]] == [e["sha256"] for e in entries]
    # A sample file changed after sealing: the worker refuses it, naming the dataset.
    with open(entries[0]["path"], "r+b") as fh:
        fh.seek(-8, 2)
        fh.write(b"\x00" * 8)
    manager.submit("t", solve_campaign_job, spec)
    st = manager.wait("t", 60)
    assert st.status == "failed" and "dataset 1" in st.error and "sha256" in st.error


def test_a_worker_process_ends_when_its_pool_is_sigkilled(tmp_path):
    """The pool's process is SIGKILLed (a daemon or `benchd worker` under kill -9) while a
    job computes without reporting: the job's process ends too, within seconds, instead of
    computing on for nobody."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    pid_file = tmp_path / "job.pid"
    code = ("import sys, time\n"
            "from benchd.jobs import JobManager\n"
            "from test_jobs import silent_job\n"
            "m = JobManager(1)\n"
            f"m.submit('s', silent_job, {str(pid_file)!r})\n"
            "time.sleep(600)\n")
    here = Path(__file__).resolve().parent
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(here.parent), str(here)]))
    pool = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        deadline = time.monotonic() + 60
        while not pid_file.exists() or not pid_file.read_text():
            assert time.monotonic() < deadline and pool.poll() is None, "the job never ran"
            time.sleep(0.05)
        job = int(pid_file.read_text())
        os.kill(job, 0)  # running
        pool.send_signal(signal.SIGKILL)
        assert pool.wait(30) == -signal.SIGKILL
        deadline = time.monotonic() + 30
        while True:
            try:
                os.kill(job, 0)
            except ProcessLookupError:
                break
            try:  # reaped by init, or a zombie of this test's process tree: gone either way
                if Path(f"/proc/{job}/stat").read_text().split()[2] == "Z":
                    break
            except FileNotFoundError:
                break
            assert time.monotonic() < deadline, f"job process {job} outlived its pool"
            time.sleep(0.1)
    finally:
        if pool.poll() is None:
            pool.kill()


def test_the_solve_job_holds_one_dataset_at_a_time(tmp_path, monkeypatch):
    """The daemon's solve reads each sealed file when the solve visits it (issue 15): never
    more than one dataset's samples alive at once, and the same result as before."""
    import gc
    import weakref

    from benchd import sealed_datasets
    from solver.simulator import simulate_campaign

    sim = simulate_campaign(seed=3, rate_hz=50.0)
    entries = _write_sealed(tmp_path, sim)
    spec = SolveSpec.from_json({
        "campaign": _campaign_fields(sim.campaign), "datasets": entries,
        "options": {"mode": "gauss-newton", "velocity_only": False},
        "software": {"name": "benchd", "version": "test"}})
    alive: list[weakref.ref] = []
    peak, loads = [0], [0]
    load = sealed_datasets.SealedDatasets._load

    def counting_load(self, i):
        loads[0] += 1
        ds = load(self, i)
        gc.collect()
        live = [r for r in alive if r() is not None]
        alive[:] = live + [weakref.ref(ds.gyro)]
        peak[0] = max(peak[0], len(alive))
        return ds

    monkeypatch.setattr(sealed_datasets.SealedDatasets, "_load", counting_load)
    out = solve_campaign_job(spec, lambda f, m: None)
    assert loads[0] > len(entries)  # the passes re-read the files, nothing was kept
    assert peak[0] <= 2, peak[0]  # the one being read and, at most, the one just finished
    from benchd.certificate import cal_vector

    z = (cal_vector(out["calibration"]) - sim.truth.vector) / cal_vector(out["sigma"])
    assert np.all(np.abs(z) < 4.0), z
