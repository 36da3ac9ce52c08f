"""Memory and event-loop figures of the heavy API paths, on a real `benchd serve` process.

    .venv/bin/python bench/reliability_bench.py [--samples 500000] [--parallel 6]

A data dir is prepared with one campaign of 2 complete datasets of ``--samples`` records each
(sealed sample files, as the bench records them).  Then, against `benchd serve` on it:

1. ``--parallel`` GETs of ``/api/datasets/{id}/samples.csv`` at once (max_downloads raised to
   that number so that all of them stream): the daemon's peak RSS above its idle RSS, and
   the slowest ``/api/health`` answer meanwhile;
2. one ``/api/campaigns/{id}/export``: peak RSS above idle;
3. the import of a zip holding one CSV of ``--samples`` rows: the slowest ``/api/health``
   answer while it runs (the event-loop stall) and the import's duration.

RSS is sampled from /proc/<pid>/status every 20 ms.  Medians are not taken: each figure is
one run; the machine is shared, so read them as orders of magnitude.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import io
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
TOKEN = "bench-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        m = re.search(r"VmRSS:\s+(\d+) kB", f.read())
    return int(m.group(1)) / 1024 if m else float("nan")


class Watch:
    """Peak RSS of ``pid`` and the slowest /api/health answer while the block runs."""

    def __init__(self, pid: int, base: str) -> None:
        self.pid, self.base = pid, base
        self.peak = 0.0
        self.worst_health = 0.0
        self._stop = threading.Event()

    def __enter__(self) -> Watch:
        self.idle = rss_mb(self.pid)
        self._threads = [threading.Thread(target=self._rss, daemon=True),
                         threading.Thread(target=self._health, daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def _rss(self) -> None:
        while not self._stop.wait(0.02):
            self.peak = max(self.peak, rss_mb(self.pid))

    def _health(self) -> None:
        with httpx.Client(base_url=self.base, timeout=60) as c:
            while not self._stop.wait(0.05):
                t0 = time.monotonic()
                c.get("/api/health")
                self.worst_health = max(self.worst_health, time.monotonic() - t0)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()


def prepare(data_dir: Path, n: int) -> tuple[int, list[int]]:
    from benchd.samplefile import SampleWriter
    from benchd.storage import Storage
    from drivers.frames import SAMPLE_DTYPE
    from drivers.sim.imu import SimulatedImu

    spec = SimulatedImu(rate_hz=2000.0).campaign_fields(2000.0)
    data_dir.mkdir(parents=True, exist_ok=True)
    st = Storage(f"sqlite:///{data_dir / 'benchd.sqlite'}", data_dir=data_dir)
    rng = np.random.default_rng(1)
    items = []
    for i in range(2):
        rec = np.zeros(n, SAMPLE_DTYPE)
        rec["seq"] = np.arange(n)
        rec["t_device"] = np.arange(n) / 2000.0
        rec["gyro"] = rng.normal(0, 1e-5, (n, 3))
        rec["accel"] = rng.normal(0, 1e-3, (n, 3)) + [0, 0, -9.81]
        rec["valid"] = True
        path = data_dir / "samples" / "bench" / f"{i}.bsmp"
        with SampleWriter(path, {"sample_kind": "rate", "sample_rate_hz": 2000.0}) as w:
            for k in range(0, n, 1 << 16):
                w.append(rec[k:k + (1 << 16)])
        from benchd.samplefile import file_sha256

        items.append({"plate": next(iter(spec["plates"])), "sample_path": str(path),
                      "checksum": file_sha256(path), "n_samples": n})
    camp = st.import_campaign(spec, items)
    ids = [d.id for d in st.list_datasets(camp.id)]
    st.close()
    return camp["id"], ids


def import_zip(n: int) -> bytes:
    import dataclasses

    from solver.io.campaign import write_campaign
    from solver.simulator import simulate_campaign

    sim = simulate_campaign("standard", seed=1, rate_hz=100.0)
    ds = sim.campaign.datasets[0]
    reps = int(np.ceil(n / ds.n))
    big = dataclasses.replace(ds, gyro=np.tile(ds.gyro, (reps, 1))[:n],
                              accel=np.tile(ds.accel, (reps, 1))[:n])
    camp = dataclasses.replace(sim.campaign, datasets=(big,))
    root = write_campaign(Path(tempfile.mkdtemp(prefix="benchd-rb-")) / "c", camp)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for p in sorted(root.rglob("*")):
            zf.write(p, p.relative_to(root).as_posix())
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=500_000)
    ap.add_argument("--parallel", type=int, default=6)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="benchd-rb-") as tmp:
        data = Path(tmp) / "var"
        cid, ids = prepare(data, a.samples)
        env = dict(os.environ, BENCHD_MAX_DOWNLOADS=str(a.parallel))
        cmd = [str(Path(sys.executable).with_name("benchd")), "serve", "--port", "0",
               "--data-dir", str(data), "--token", TOKEN,
               "--device", "sim://?format=kvh1750&rate=200&speed=1&seed=1"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, env=env)
        try:
            base = None
            for _ in range(200):
                m = re.search(r"(http://127\.0\.0\.1:\d+)/", proc.stdout.readline())
                if m:
                    base = m.group(1)
                    break
            assert base, "benchd serve did not start"
            c = httpx.Client(base_url=base, headers=AUTH, timeout=600)
            time.sleep(2.0)

            def get_csv(i: int) -> int:
                n = 0
                with httpx.Client(base_url=base, timeout=600) as cc, cc.stream(
                        "GET", f"/api/datasets/{ids[i % 2]}/samples.csv") as r:
                    assert r.status_code == 200, r.status_code
                    for chunk in r.iter_bytes():
                        n += len(chunk)
                return n

            with Watch(proc.pid, base) as w, cf.ThreadPoolExecutor(a.parallel) as ex:
                t0 = time.monotonic()
                sizes = list(ex.map(get_csv, range(a.parallel)))
                dt = time.monotonic() - t0
            print(f"{a.parallel} parallel samples.csv of {a.samples} samples "
                  f"({sizes[0] / 2**20:.0f} MiB each) in {dt:.1f} s: RSS idle {w.idle:.0f} MB, "
                  f"peak {w.peak:.0f} MB (+{w.peak - w.idle:.0f} MB); slowest /api/health "
                  f"{w.worst_health * 1000:.0f} ms")
            with Watch(proc.pid, base) as w:
                t0 = time.monotonic()
                r = c.get(f"/api/campaigns/{cid}/export")
                dt = time.monotonic() - t0
            assert r.status_code == 200, r.text[:200]
            print(f"campaign export of 2 x {a.samples} samples ({len(r.content) / 2**20:.0f} "
                  f"MiB zip) in {dt:.1f} s: RSS idle {w.idle:.0f} MB, peak {w.peak:.0f} MB "
                  f"(+{w.peak - w.idle:.0f} MB)")
            blob = import_zip(a.samples)
            with Watch(proc.pid, base) as w:
                t0 = time.monotonic()
                r = c.post("/api/campaigns/import",
                           files={"file": ("big.zip", blob, "application/zip")})
                dt = time.monotonic() - t0
            assert r.status_code == 201, r.text[:300]
            print(f"import of a zip with one CSV of {a.samples} rows ({len(blob) / 2**20:.0f} "
                  f"MiB zipped) in {dt:.1f} s: slowest /api/health meanwhile "
                  f"{w.worst_health * 1000:.0f} ms; RSS peak +{w.peak - w.idle:.0f} MB")
            c.close()
        finally:
            proc.terminate()
            proc.wait(30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
