"""`benchd solve` reads campaign.json once and each dataset file once (issue 26), and the
result's ``inputs`` digests are those of the bytes it read.

The opens are counted by the kernel (inotify IN_OPEN on the campaign directory), so every
open counts: by Python, by pyarrow's C++ reader, by numpy, in the command's process and in
its worker processes alike.  The closes are watched too: inotify merges an event into an
identical one still queued, so without them two opens in a row would count as one.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from solver.io.campaign import write_campaign
from solver.simulator import simulate_campaign

BENCHD = Path(sys.executable).with_name("benchd")
if not BENCHD.exists():  # pragma: no cover - a venv without the console script
    BENCHD = Path(shutil.which("benchd") or "benchd")

IN_OPEN = 0x00000020
IN_CLOSE = 0x00000008 | 0x00000010  # IN_CLOSE_WRITE | IN_CLOSE_NOWRITE
IN_Q_OVERFLOW = 0x00004000
EVENT = struct.Struct("iIII")  # struct inotify_event: wd, mask, cookie, len (then the name)


class OpenCounter:
    """Opens of the files directly inside ``directory``, counted by the kernel."""

    def __init__(self, directory: Path) -> None:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
            self.fd = libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        except (OSError, AttributeError):
            pytest.skip("inotify is not available on this system")
        if self.fd < 0:
            pytest.skip(f"inotify_init1 failed: errno {ctypes.get_errno()}")
        if libc.inotify_add_watch(self.fd, os.fsencode(directory), IN_OPEN | IN_CLOSE) < 0:
            os.close(self.fd)
            pytest.skip(f"inotify_add_watch failed: errno {ctypes.get_errno()}")

    def counts(self) -> Counter[str]:
        out: Counter[str] = Counter()
        while True:
            try:
                buf = os.read(self.fd, 1 << 16)
            except BlockingIOError:
                break
            off = 0
            while off < len(buf):
                _, mask, _, n = EVENT.unpack_from(buf, off)
                assert not mask & IN_Q_OVERFLOW, "inotify queue overflow: opens were lost"
                name = buf[off + EVENT.size: off + EVENT.size + n].rstrip(b"\0")
                if name and mask & IN_OPEN:
                    out[os.fsdecode(name)] += 1
                off += EVENT.size + n
        os.close(self.fd)
        return out


@pytest.mark.parametrize(("binary", "jobs"), [(False, 1), (True, 2)])
def test_solve_reads_every_file_once(tmp_path: Path, binary: bool, jobs: int) -> None:
    sc = simulate_campaign(seed=4, max_datasets=4)
    root = write_campaign(tmp_path / "camp", sc.campaign, binary=binary,
                          extra_files={"truth.json": {"note": "not an input"}})
    files = sorted(p.name for p in root.iterdir())
    csvs = sorted(f for f in files if f.endswith(".csv"))
    npys = sorted(f for f in files if f.endswith(".npy"))
    assert len(csvs) == 4 and len(npys) == (4 if binary else 0)
    counter = OpenCounter(root)
    out = tmp_path / "result.json"
    p = subprocess.run([str(BENCHD), "solve", str(root), "--out", str(out), "--quiet",
                        "--jobs", str(jobs)], capture_output=True, text=True, timeout=600)
    opens = counter.counts()
    assert p.returncode in (0, 3), p.stderr  # 3: a verdict other than ok (4 datasets)
    assert opens == Counter({name: 1 for name in ["campaign.json", *csvs, *npys]}), opens
    # The recorded digests are those of the files' bytes, in campaign.json's order.
    inputs = json.loads(out.read_text())["inputs"]
    listed = [d["file"] for d in json.loads((root / "campaign.json").read_bytes())["datasets"]]
    assert [d["file"] for d in inputs] == ["campaign.json", *listed]
    for d in inputs:
        assert d["sha256"] == hashlib.sha256((root / d["file"]).read_bytes()).hexdigest()
