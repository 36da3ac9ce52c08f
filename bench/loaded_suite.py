"""`make test` on a loaded machine, repeatedly (issue 16: "passes 5 times in a row").

Each round clones the checkout's HEAD ``--copies`` times and runs ``.ci/run`` (that is,
`make test` from a fresh clone) in every copy at once, so the suites load each other; extra
busy-loop processes (``--burners``) add more.  It prints one row per run (exit status, wall
time, the pytest summaries, the failed tests) with the load average seen during the round,
and how many runs in a row passed.

    .venv/bin/python bench/loaded_suite.py --copies 3 --rounds 2
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUMMARY = re.compile(r"^=*\s*(\d+ (?:passed|failed|error).*?) in [\d.]+s", re.M)
FAILED = re.compile(r"^(?:FAILED|ERROR) (\S+)", re.M)


def _clone(dest: Path) -> None:
    subprocess.run(["git", "clone", "-q", str(ROOT), str(dest)], check=True)


def _watch_load(stop: threading.Event, seen: list[float]) -> None:
    while not stop.wait(5.0):
        seen.append(os.getloadavg()[0])


def _round(k: int, copies: int, burners: int, keep: bool) -> list[dict]:
    base = Path(tempfile.mkdtemp(prefix=f"benchd-loaded-{k}-"))
    dirs = [base / f"c{i}" for i in range(copies)]
    for d in dirs:
        _clone(d)
    burn = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(burners)]
    seen: list[float] = []
    stop = threading.Event()
    watcher = threading.Thread(target=_watch_load, args=(stop, seen), daemon=True)
    watcher.start()
    t0 = time.monotonic()
    procs = []
    for d in dirs:
        log = open(d / "ci.log", "wb")
        env = {**os.environ, "CI": "true"}
        procs.append((d, log, subprocess.Popen(["bash", ".ci/run"], cwd=d, stdout=log,
                                               stderr=subprocess.STDOUT, env=env), t0))
    rows = []
    for d, log, p, t in procs:
        rc = p.wait()
        log.close()
        text = (d / "ci.log").read_text(errors="replace")
        rows.append({"dir": d, "rc": rc, "min": (time.monotonic() - t) / 60,
                     "summaries": SUMMARY.findall(text), "failed": FAILED.findall(text)})
    stop.set()
    for b in burn:
        b.kill()
        b.wait()
    for r in rows:
        r["load_max"] = max(seen, default=0.0)
        r["load_median"] = statistics.median(seen) if seen else 0.0
    if not keep and all(r["rc"] == 0 for r in rows):
        shutil.rmtree(base, ignore_errors=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--copies", type=int, default=3, help="suites run at the same time")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--burners", type=int, default=0, help="extra busy-loop processes")
    ap.add_argument("--keep", action="store_true", help="keep the clones of green rounds")
    a = ap.parse_args(argv)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=True).stdout.strip()
    print(f"HEAD {head}: {a.rounds} rounds of {a.copies} fresh-clone `.ci/run` at once, "
          f"{a.burners} busy loops, {os.cpu_count()} cores", flush=True)
    streak = best = 0
    runs = 0
    for k in range(1, a.rounds + 1):
        for r in _round(k, a.copies, a.burners, a.keep):
            runs += 1
            ok = r["rc"] == 0
            streak = streak + 1 if ok else 0
            best = max(best, streak)
            print(f"round {k} {r['dir'].name}: {'green' if ok else 'FAILED'} (exit {r['rc']}) "
                  f"{r['min']:.1f} min, load average median {r['load_median']:.1f} "
                  f"max {r['load_max']:.1f}; {' + '.join(r['summaries']) or 'no summary'}"
                  + (f"; failed: {', '.join(r['failed'])} (log {r['dir']}/ci.log)"
                     if r["failed"] else ""), flush=True)
    print(f"{runs} runs; longest green streak {best}; last {streak} green in a row")
    return 0 if streak == runs else 1


if __name__ == "__main__":
    raise SystemExit(main())
