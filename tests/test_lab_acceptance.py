"""Issue 13's acceptance: a lab on one real PostgreSQL server (conftest_pg).  Two
`benchd serve` processes (bench ids bench-1 and bench-2, two simulated IMUs behind ptys read
through the real serial driver) record a dataset each at the same time; a solve submitted on
bench 1 (its daemons run no solves: solve_worker = external) runs on a `benchd worker`; that
worker is SIGKILLed mid-solve -- its solve held, by BENCHD_HOLD_AT=solve_progress, right
after it reported a progress above 0, so it cannot finish first; the test waits until the
worker stored that progress with its lease -- and a second
worker, started after the kill, finishes it once its lease expired: exactly once (one start
per worker, one completion, by the second).  Both benches' datasets are intact (sha256 of
the sample files against the sealed checksums), each names its bench, and a restart of
bench 1 leaves bench 2's active dataset alone."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from helpers.cli import BENCHD
from helpers.files import sha256, small_campaign_zip
from helpers.rest_flow import AUTH, RATE, campaign_spec, run_dataset
from helpers.serve import start_daemon
from helpers.waits import wait_for
from sqlalchemy import create_engine, select

from benchd import schema as S
from benchd.storage import normalize_url
from drivers.sim.serial_device import SimSerialDevice

LEASE_S = 3  # the workers' lease: the second worker takes over this long after the kill
T0 = time.monotonic()


def phase(what: str) -> None:
    """Wall time of each phase in the test's output (the suite's budget is watched)."""
    print(f"[lab acceptance {time.monotonic() - T0:7.1f} s] {what}", flush=True)


def _bench(tmp_path: Path, pg: str, bench_id: str, dev: SimSerialDevice):
    return start_daemon(tmp_path / bench_id, dev, None, BENCHD_DATABASE_URL=pg,
                        BENCHD_BENCH_ID=bench_id, BENCHD_SOLVE_WORKER="external",
                        BENCHD_MOTION_START_TIMEOUT_S="300")


def _worker(tmp_path: Path, pg: str, name: str, **env: str) -> subprocess.Popen:
    log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115  (closed with the process)
    e = dict(os.environ, BENCHD_DATABASE_URL=pg, **env)
    e.pop("BENCHD_CRASH_AT", None)
    return subprocess.Popen([BENCHD, "worker", "--name", name, "--lease-s", str(LEASE_S),
                             "--poll-s", "0.2"], stdout=log, stderr=subprocess.STDOUT,
                            env=e)


def _stop(proc: subprocess.Popen | None) -> None:
    if proc is not None and proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


@pytest.mark.slow
def test_two_benches_and_workers_on_one_postgresql(tmp_path, pg_url) -> None:
    global T0
    T0 = time.monotonic()
    engine = create_engine(normalize_url(pg_url))
    devs = [SimSerialDevice("kvh1750", rate_hz=RATE, speed=10.0, seed=s) for s in (31, 32)]
    procs: list[subprocess.Popen | None] = []
    try:
        for d in devs:
            d.start()
        # both start at once (the schema is created once: dbmigrate's advisory lock)
        with ThreadPoolExecutor(2) as ex:
            started = list(ex.map(lambda a: _bench(tmp_path, pg_url, *a),
                                  (("bench-1", devs[0]), ("bench-2", devs[1]))))
        (p1, u1), (p2, u2) = started
        procs += [p1, p2]
        c1, c2 = (httpx.Client(base_url=u, headers=AUTH, timeout=120) for u in (u1, u2))
        for c in (c1, c2):
            wait_for(lambda c=c: c.get("/api/device").json()["samples"] > 0, 30)
        phase("two benches up")
        cids = [c.post("/api/campaigns", json=campaign_spec(d.imu)).json()["id"]
                for c, d in ((c1, devs[0]), (c2, devs[1]))]

        # each bench records a dataset, at the same time
        recorded: dict[str, int] = {}
        errors: list[BaseException] = []

        def record(name: str, c: httpx.Client, dev: SimSerialDevice, cid: int) -> None:
            try:
                recorded[name] = run_dataset(c, dev, cid, dev.imu.expected_next()[0])
            except BaseException as err:  # reported by the main thread
                errors.append(err)

        threads = [threading.Thread(target=record, args=a) for a in
                   (("bench-1", c1, devs[0], cids[0]), ("bench-2", c2, devs[1], cids[1]))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(300)
        assert not errors, errors
        assert set(recorded) == {"bench-1", "bench-2"}
        phase("both datasets recorded")

        # a solve submitted on bench 1 waits in the queue: no daemon runs solves here
        blob = small_campaign_zip()
        r = c1.post("/api/campaigns/import", files={"file": ("c.zip", blob, "application/zip")})
        assert r.status_code == 201, r.text
        imported = r.json()
        r = c1.post(f"/api/campaigns/{imported['id']}/solves", json={})
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        assert c2.get(f"/api/solves/{sid}").json()["status"] == "queued"  # lab-wide

        def row() -> dict:
            with engine.connect() as conn:
                return dict(conn.execute(select(S.solves).where(S.solves.c.id == sid))
                            .one()._mapping)

        phase("solve queued")
        w1 = _worker(tmp_path, pg_url, "worker-1", BENCHD_HOLD_AT="solve_progress")
        procs.append(w1)
        held = wait_for(lambda: (lambda s: s if s["lease_owner"] == "worker-1"
                                 and s["progress"] > 0 else None)(row()), 120, 0.05)
        assert held["status"] == "running" and held["attempts"] == 1
        w1.send_signal(signal.SIGKILL)  # mid-solve
        assert w1.wait(30) == -signal.SIGKILL
        s = row()
        assert (s["status"], s["lease_owner"], s["result"]) == ("running", "worker-1", None)

        phase("worker 1 killed mid-solve")
        w2 = _worker(tmp_path, pg_url, "worker-2")
        procs.append(w2)
        done = wait_for(lambda: (lambda j: j if j["status"] in ("done", "failed") else None)(
            c1.get(f"/api/solves/{sid}").json()), 300, 0.2)
        assert done["status"] == "done", done["error"]
        phase("worker 2 finished the solve")
        s = row()
        assert s["lease_owner"] == "worker-2" and s["attempts"] == 2
        assert {i["dataset_id"] for i in s["result"]["inputs"]} == {
            d["id"] for d in imported["datasets"]}
        with engine.connect() as conn:
            audit = [dict(r._mapping) for r in conn.execute(
                select(S.audit).where(S.audit.c.target == f"solve:{sid}",
                                      S.audit.c.action == "solve_status")
                .order_by(S.audit.c.id))]
        steps = [(a["actor"], a["detail"]["to"]) for a in audit]
        assert steps == [("worker-1", "running"), ("worker-2", "running"),
                         ("worker-2", "done")], steps

        # both benches' datasets are intact and their own
        for name, c in (("bench-1", c1), ("bench-2", c2)):
            d = c.get(f"/api/datasets/{recorded[name]}").json()
            assert d["state"] == "complete" and d["bench_id"] == name
            assert d["n_samples"] > 0 and sha256(d["sample_path"]) == d["checksum"]
            assert {t["bench_id"] for t in d["transitions"]} == {name}

        # bench 2 arms a dataset; bench 1 restarts: its recovery leaves bench 2's alone
        plate = devs[1].imu.expected_next()[0]
        armed = c2.post(f"/api/campaigns/{cids[1]}/datasets", json={"plate": plate}).json()
        assert armed["state"] == "armed"
        c1.close()
        _stop(p1)
        p1, u1 = _bench(tmp_path, pg_url, "bench-1", devs[0])
        procs.append(p1)
        c1 = httpx.Client(base_url=u1, headers=AUTH, timeout=120)
        assert c1.get("/api/health").status_code == 200
        assert c2.get(f"/api/datasets/{armed['id']}").json()["state"] == "armed"
        r = c1.post(f"/api/datasets/{armed['id']}/actions", json={"action": "abort"})
        assert r.status_code == 409, r.text
        assert c2.get(f"/api/datasets/{armed['id']}").json()["state"] == "armed"
        phase("bench 1 restarted")
        c1.close()
        c2.close()
    finally:
        for p in reversed(procs):
            _stop(p)
        for d in devs:
            d.close()
        engine.dispose()
        for f in tmp_path.glob("worker-*.log"):
            sys.stdout.write(f"--- {f.name}\n{f.read_text()[-2000:]}\n")
