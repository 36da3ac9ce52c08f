"""Soak: the daemon on a simulated 2 kHz KVH for a configurable time, recording datasets
back to back with faults injected between them and 3 SSE clients connected.

    .venv/bin/python bench/soak.py [--seconds 600] [--rate 2000] [--json]

The daemon (the real ASGI app under uvicorn, in this process so that the simulated device's
fault switch is reachable) reads ``sim://`` (a pty IMU through the real serial driver).  A
technician thread records datasets continuously; between datasets (while nothing records)
the device injects CRC errors, garbage bursts, duplicated and lost frames.  Printed:

  samples received / recorded / lost (lost = missing without being accounted for: driver
  losses beyond the injected ones, ring-reader overruns, holes in recorded files),
  faults injected / detected (device record vs the driver counters, per kind),
  memory: RSS sampled every 10 s; the growth and the least-squares slope from the end of
  the warm-up (the first 5 minutes, or a quarter of a shorter run) to the end, and CPU share.

The RSS is the whole process as `make run` has it: the simulated device's own record is
bounded (drivers.sim.faults.Record keeps runs and sparse indices), so nothing is compacted
or subtracted.  Goals: 0 lost, every fault detected, RSS growth <= 5 MB after the warm-up.
Exit status 0 when all goals hold.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TOKEN = "soak-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
FINAL = ("complete", "rejected", "interrupted", "aborted")


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def native_memory() -> dict[str, float]:
    """Where RSS that the Python heap does not explain sits: SQLite's own allocator
    (page caches of every pooled connection) and glibc's free-but-held arena memory (the RSS
    that ``malloc_trim`` returns)."""
    import _sqlite3
    import ctypes

    out: dict[str, float] = {}
    try:
        used = ctypes.CDLL(_sqlite3.__file__).sqlite3_memory_used
        used.restype = ctypes.c_int64
        out["sqlite_mb"] = round(used() / 2**20, 2)
    except (OSError, AttributeError):
        pass
    try:
        before = rss_bytes()
        ctypes.CDLL("libc.so.6").malloc_trim(0)
        out["malloc_trim_returned_mb"] = round((before - rss_bytes()) / 2**20, 2)
    except (OSError, AttributeError):
        pass
    return out


def slope_mb_per_min(samples: list[tuple[float, int]]) -> float:
    """Least-squares RSS slope [MB/min] of (monotonic time, RSS bytes) samples."""
    if len(samples) < 3:
        return float("nan")
    t = np.array([s[0] for s in samples]) / 60.0
    m = np.array([s[1] for s in samples]) / 2**20
    return float(np.polyfit(t - t[0], m, 1)[0])


def campaign(imu: Any, rate: float) -> dict[str, Any]:
    return imu.campaign_fields(rate, serial="SOAK-1", model="simulated KVH")


class Soak:
    def __init__(self, seconds: float, rate: float, speed: float, data_dir: Path) -> None:
        import uvicorn

        from benchd.app import create_app
        from benchd.settings import load_settings

        self.seconds, self.rate = seconds, rate
        self.trace = 0  # --trace-malloc: report the N largest heap growths
        self.settings = load_settings(
            None, data_dir=data_dir, token=TOKEN, port=0, min_rest_s=3.0, max_motion_s=120.0,
            ring_seconds=20.0,  # a full ring before the RSS baseline (its pages are touched)
            device_url=f"sim://?format=kvh1750&rate={rate:g}&speed={speed:g}&seed=17")
        self.app = create_app(self.settings)
        cfg = uvicorn.Config(self.app, host="127.0.0.1", port=0, log_level="warning",
                             access_log=False, lifespan="on")
        self.server = uvicorn.Server(cfg)
        self.stop = threading.Event()
        self.errors: list[str] = []
        self.datasets: list[int] = []
        self.sse_events = [0, 0, 0]
        self.injections = 0

    # --- plumbing --------------------------------------------------------------------------
    def _serve(self) -> None:
        self.server.run()

    def base(self) -> str:
        for s in self.server.servers:
            for sock in s.sockets:
                return f"http://127.0.0.1:{sock.getsockname()[1]}"
        raise RuntimeError("server not bound")

    def _sse(self, i: int) -> None:
        import httpx

        while not self.stop.is_set():
            try:
                with httpx.Client(base_url=self.base(), timeout=5) as c, \
                        c.stream("GET", "/api/events") as r:
                    for line in r.iter_lines():
                        if line.startswith("data:"):
                            self.sse_events[i] += 1
                        if self.stop.is_set():
                            return
            except httpx.HTTPError as err:
                if not self.stop.is_set():
                    self.errors.append(f"sse {i}: {err!r}")
                    time.sleep(1)

    def _inject_between(self, dev: Any) -> None:
        """A short fault burst while nothing records (faults while recording would reject
        the dataset, by design; this soak measures the daemon, not the rule)."""
        dev.inject(flip=0.02, garbage=0.05, duplicate=0.02, lose=0.01, garbage_max=24)
        time.sleep(0.5)
        dev.inject(flip=0.0, garbage=0.0, duplicate=0.0, lose=0.0)
        self.injections += 1
        time.sleep(0.3)

    def _technician(self, c: Any, cid: int, dev: Any) -> None:
        import httpx

        while not self.stop.is_set():
            try:
                self._next_dataset(c, cid, dev)
            except httpx.HTTPError as err:  # counted as an error, the soak goes on
                self.errors.append(f"technician: {err!r}")
                time.sleep(1.0)

    def _next_dataset(self, c: Any, cid: int, dev: Any) -> None:
        if True:
            self._inject_between(dev)
            # A dataset that ended during a motion leaves the simulated IMU moving: the
            # technician waits for it to stop before putting it on the plate again.
            end = time.monotonic() + 120
            while dev.moving and time.monotonic() < end and not self.stop.is_set():
                time.sleep(0.1)
            plate = dev.imu.expected_next()[0]
            r = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate})
            if r.status_code != 201:
                self.errors.append(f"arm: {r.status_code} {r.text[:200]}")
                return
            did = r.json()["id"]
            self.datasets.append(did)
            self._one_dataset(c, dev, did)

    def _one_dataset(self, c: Any, dev: Any, did: int) -> None:
        def state(did: int) -> dict:
            return c.get(f"/api/datasets/{did}").json()

        def wait(pred: Any, timeout: float) -> bool:
            end = time.monotonic() + timeout
            while time.monotonic() < end and not self.stop.is_set():
                if pred():
                    return True
                time.sleep(0.1)
            return False

        c.post(f"/api/datasets/{did}/actions", json={"action": "locked"})
        wait(lambda: state(did)["state"] in ("ready", *FINAL), 60)
        if state(did)["state"] == "ready":
            c.post(f"/api/datasets/{did}/actions", json={"action": "unlocked"})
            wait(lambda: not dev.moving or state(did)["state"] in FINAL, 120)
            time.sleep(1.0)  # let the stillness detector see the end rest (pipeline lag)
            still_polls = [0]

            def settled() -> bool:  # still on 5 polls in a row (~0.5 s): a real end rest
                d = state(did)
                live = d.get("live") or {}
                still_polls[0] = still_polls[0] + 1 if live.get("still") else 0
                return still_polls[0] >= 5 or d["state"] in FINAL

            wait(settled, 30)
            if state(did)["state"] == "motion":
                c.post(f"/api/datasets/{did}/actions", json={"action": "locked"})
        if not wait(lambda: state(did)["state"] in FINAL, 60):
            c.post(f"/api/datasets/{did}/actions", json={"action": "abort"})
            wait(lambda: state(did)["state"] in FINAL, 10)

    # --- the run -----------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        import httpx

        from benchd.samplefile import read_samples
        from drivers.sim.faults import SENT

        srv = threading.Thread(target=self._serve, name="soak-uvicorn", daemon=True)
        srv.start()
        t_end = time.monotonic() + 60
        while not self.server.started:
            if time.monotonic() > t_end:
                raise RuntimeError("server did not start")
            time.sleep(0.05)
        bench = self.app.state.bench
        c = httpx.Client(base_url=self.base(), headers=AUTH, timeout=120)
        while bench.samples == 0:
            time.sleep(0.05)
        dev = bench.driver.device
        cid = c.post("/api/campaigns", json=campaign(dev.imu, self.rate)).json()["id"]
        sse = [threading.Thread(target=self._sse, args=(i,), daemon=True) for i in range(3)]
        for t in sse:
            t.start()
        tech = threading.Thread(target=self._technician, args=(c, cid, dev), daemon=True)

        wall0, cpu0 = time.monotonic(), time.process_time()
        tech.start()
        warm = min(300.0, self.seconds / 4)
        series: list[tuple[float, int]] = []  # (seconds since start, RSS) every 10 s
        t_end = wall0 + self.seconds
        next_at = wall0
        snap0 = None
        while True:
            now = time.monotonic()
            if self.trace and snap0 is None and now - wall0 >= warm:
                snap0 = tracemalloc.take_snapshot()
            if now >= next_at:
                series.append((now - wall0, rss_bytes()))
                next_at += min(10.0, self.seconds / 20)
            if now >= t_end:
                break
            time.sleep(max(0.0, min(next_at, t_end) - now))
        native = native_memory()
        growth = []
        if self.trace:
            top = tracemalloc.take_snapshot().compare_to(snap0, "traceback")
            growth = [f"{d.size_diff / 1024:+.0f} kB in {d.count_diff:+d} blocks: "
                      + " <- ".join(f"{f.filename.rsplit('/', 2)[-1]}:{f.lineno}"
                                    for f in d.traceback[:4])
                      for d in top[: self.trace]]
        self.stop.set()
        tech.join(120)
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
        after = [s for s in series if s[0] >= warm]
        rss0, rss1 = after[0][1], series[-1][1]
        # Stop the device cleanly, let the daemon drain, then account.
        dev.finish_after(1.0)
        dev.finished.wait(30)
        time.sleep(1.0)
        counters = bench.driver.counters.as_dict()
        rec = dev.record
        fate = rec.fate
        sent = np.flatnonzero(fate == SENT)
        seen = fate[sent[0]: sent[-1] + 1]
        injected = {
            "crc_errors": int(np.count_nonzero(fate == 2)),
            "lost_frames": int(np.count_nonzero(seen != SENT)),
            "duplicates": int(np.count_nonzero(rec.duplicated[fate == SENT])),
            "garbage_bytes": int(rec.garbage.sum()),
        }
        detected = {
            "crc_errors": counters["crc_errors"],
            "lost_frames": counters["lost"],
            "duplicates": counters["duplicates"],
            "garbage_bytes": counters["bytes_skipped"] - (rec.junk_bytes - int(rec.garbage.sum())),
        }
        ring_lost = sum(bench.stats()["ring_lost"].get(k, 0) for k in ("recorder",))
        recorded, holes, states = 0, 0, {}
        for did in self.datasets:
            d = bench.storage.get_dataset(did, with_transitions=False)
            states[d.state] = states.get(d.state, 0) + 1
            if d.sample_path and d.checksum:
                sf = read_samples(d.sample_path)
                recorded += sf.records.size
                if sf.records.size > 1:
                    holes += int(np.sum(np.diff(sf.records["seq"]) - 1))
        lost = (counters["lost"] - injected["lost_frames"]) + ring_lost + holes
        self.server.should_exit = True
        srv.join(30)
        c.close()
        return {
            "seconds": round(wall, 1), "rate_hz": self.rate,
            "samples_received": int(bench.samples), "samples_recorded": int(recorded),
            "lost": int(lost), "ring_lost_recorder": int(ring_lost), "file_holes": int(holes),
            "datasets": states, "fault_bursts": self.injections,
            "faults_injected": injected, "faults_detected": detected,
            "all_faults_detected": injected == detected,
            "warmup_s": round(warm, 1),
            "rss_growth_mb": round((rss1 - rss0) / 2**20, 2),
            "rss_slope_mb_per_min": round(slope_mb_per_min(after), 4),
            "rss_start_mb": round(series[0][1] / 2**20, 1),
            "rss_after_warmup_mb": round(rss0 / 2**20, 1),
            "sim_record_kb": round(rec.nbytes() / 1024, 1),
            "rss_series_mb": [[round(t), round(m / 2**20, 1)] for t, m in series],
            "reasons": sorted({bench.storage.get_dataset(d, with_transitions=False).reason
                               for d in self.datasets})[:5],
            "rss_mb": round(rss1 / 2**20, 1),
            "cpu_share": round(cpu / wall, 3),
            "sse_events": list(self.sse_events),
            "errors": self.errors[:10], "thread_errors": len(bench.thread_errors),
            "python_heap_growth": growth, "native_memory": native,
        }


def goals_met(r: dict[str, Any], max_rss_mb: float = 5.0) -> list[str]:
    bad = []
    if r["lost"] != 0:
        bad.append(f"lost {r['lost']} samples (goal 0)")
    if not r["all_faults_detected"]:
        bad.append(f"faults injected {r['faults_injected']} != detected {r['faults_detected']}")
    if r["rss_growth_mb"] > max_rss_mb:
        bad.append(f"RSS grew {r['rss_growth_mb']} MB (goal <= {max_rss_mb} MB)")
    if r["errors"] or r["thread_errors"]:
        bad.append(f"errors: {r['errors']} thread errors: {r['thread_errors']}")
    if min(r["sse_events"]) == 0:
        bad.append("an SSE client received nothing")
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--rate", type=float, default=2000.0, help="simulated device rate [Hz]")
    ap.add_argument("--speed", type=float, default=1.0, help="simulated clock speed")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--trace-malloc", type=int, default=0, metavar="N",
                    help="trace Python allocations (slower) and print the N places whose "
                         "heap grew most from the end of the warm-up to the end")
    a = ap.parse_args(argv)
    if not a.seconds > 0:
        ap.error("--seconds must be > 0")
    with tempfile.TemporaryDirectory(prefix="benchd-soak-") as tmp:
        if a.trace_malloc:
            tracemalloc.start(4)
        soak = Soak(a.seconds, a.rate, a.speed, Path(tmp))
        soak.trace = a.trace_malloc
        r = soak.run()
    bad = goals_met(r)
    if a.json:
        print(json.dumps({**r, "goals_failed": bad}))
    else:
        print(f"soak {r['seconds']} s at {r['rate_hz']:g} Hz, 3 SSE clients "
              f"({r['sse_events']} events)")
        print(f"  samples received {r['samples_received']}  recorded {r['samples_recorded']}  "
              f"lost {r['lost']}")
        print(f"  datasets {r['datasets']}  fault bursts {r['fault_bursts']}")
        print(f"  faults injected {r['faults_injected']}")
        print(f"  faults detected {r['faults_detected']}")
        print(f"  RSS growth after the first {r['warmup_s']:g} s: {r['rss_growth_mb']} MB, "
              f"slope {r['rss_slope_mb_per_min']} MB/min (RSS {r['rss_start_mb']} -> "
              f"{r['rss_after_warmup_mb']} -> {r['rss_mb']} MB)  CPU share {r['cpu_share']:.1%}")
        print(f"  simulator's record {r['sim_record_kb']} kB; reasons {r['reasons']}")
        print(f"  native memory at the end: {r['native_memory']}")
        for line in r["python_heap_growth"]:
            print(f"  heap {line}")
        print("  goals: " + ("all met" if not bad else "; ".join(bad)))
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
