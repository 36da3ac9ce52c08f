"""The soak in its short form (60 s): bench/soak.py on a simulated 2 kHz KVH with faults
injected between datasets and 3 SSE clients; 0 lost, every fault detected, RSS growth
<= 5 MB (the full 10-minute figures are in docs/reliability.md)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SOAK = Path(__file__).resolve().parent.parent / "bench" / "soak.py"


@pytest.mark.slow
def test_soak_60_s_meets_the_goals():
    p = subprocess.run([sys.executable, str(SOAK), "--seconds", "60", "--json"],
                       capture_output=True, text=True, timeout=170)
    r = json.loads(p.stdout.strip().splitlines()[-1])
    assert r["goals_failed"] == [], r
    assert p.returncode == 0
    assert r["lost"] == 0 and r["all_faults_detected"]
    assert r["faults_injected"]["crc_errors"] > 0 and r["faults_injected"]["lost_frames"] > 0
    assert r["samples_received"] > 0.9 * 60 * r["rate_hz"]
    assert r["samples_recorded"] > 0 and sum(r["datasets"].values()) >= 1
    assert r["rss_growth_mb"] <= 5.0 and min(r["sse_events"]) > 0
    assert r["sim_record_kb"] < 1024  # the device record is bounded (runs, sparse flags)
