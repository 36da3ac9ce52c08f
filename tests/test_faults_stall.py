"""A reader that is merely late must not count lost samples (issue 7, lead 1).

Under CPU load the daemon bench reported lost samples in multiples of 256 on the KVH 8-bit
counter: a receive thread that stalls lets the pty fill up (the device blocks, nothing is
dropped), then reads the backlog as one block with one host time.  Resolving counter wraps
from that host-time gap would invent whole wraps.  Here the reader runs in its own process
and is frozen with SIGSTOP (a real stall of every thread it has) while the device keeps
producing; the exact device record says nothing was dropped, so the driver must say so too.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from drivers.sim.serial_device import SimSerialDevice

RATE = 1000.0

# The reader: the real serial driver; prints its counters and the delivered sequence facts.
READER = r"""
import json, sys, time
import numpy as np
from drivers.serial_driver import SerialDriver
path, expect = sys.argv[1], int(sys.argv[2])
drv = SerialDriver(path, format="kvh1750", rate_hz=float(sys.argv[3]))
print("open", flush=True)
seqs = []
idle_since = time.monotonic()
while True:
    b = drv.read(timeout=0.2).rows
    if b.size:
        seqs.append(b["seq"].copy())
        idle_since = time.monotonic()
    elif sum(s.size for s in seqs) >= expect and time.monotonic() - idle_since > 1.0:
        break
    elif time.monotonic() - idle_since > 15:
        break
seq = np.concatenate(seqs) if seqs else np.zeros(0, np.int64)
c = drv.counters.as_dict()
drv.close()
print(json.dumps({"counters": c, "n": int(seq.size),
                  "steps": sorted(set(np.diff(seq).tolist())),
                  "span": int(seq[-1] - seq[0]) if seq.size else -1}), flush=True)
"""


def _freeze(pid: int, seconds: float) -> None:
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)


@pytest.mark.slow
def test_stalled_reader_counts_no_lost_samples():
    dev = SimSerialDevice("kvh1750", rate_hz=RATE, speed=1.0, seed=3, duration_s=6.0)
    proc = None
    try:
        proc = subprocess.Popen(
            [sys.executable, "-c", READER, dev.path, "1000", f"{RATE:g}"],
            stdout=subprocess.PIPE, text=True, cwd=os.getcwd(),
        )
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "open"
        dev.start()
        time.sleep(1.5)
        # Two stalls longer than one counter wrap (256 ms at 1 kHz), one of them > 2 wraps.
        _freeze(proc.pid, 0.45)
        time.sleep(1.0)
        _freeze(proc.pid, 0.8)
        # 6 s of data; a loaded host (load average 16) once needed more than 30 s for them.
        assert dev.finished.wait(120), dev.record.summary()
        out, _ = proc.communicate(timeout=120)
        res = json.loads(out.strip().splitlines()[-1])
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        dev.close()
    dev.raise_error()
    rec = dev.record.summary()
    fate = dev.record.fate
    sent = np.flatnonzero(fate == 0)
    c = res["counters"]
    # Delivered exactly what the device sent after the reader attached, contiguous.
    assert res["n"] == rec["sent"] == sent.size
    assert res["span"] == sent[-1] - sent[0]
    assert res["steps"] == [1]
    assert c["lost"] == 0 and c["gaps"] == 0 and c["duplicates"] == 0
    assert c["crc_errors"] == 0 and c["frames"] == rec["sent"]
