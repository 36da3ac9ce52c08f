"""The daemon returns freed heap to the system on a schedule (benchd/memtrim.py): the soak's
RSS creep was glibc keeping freed numpy blocks in its arenas."""

from __future__ import annotations

import pytest


def test_the_daemon_trims_its_heap_on_schedule(make_client: object) -> None:
    import time

    from benchd.memtrim import MemoryTrim

    t = MemoryTrim(0.05)
    if not t.available:
        pytest.skip("no glibc malloc_trim on this system")
    c = make_client(memory_trim_s=0.05)
    trim = c.app.state.memtrim
    deadline = time.monotonic() + 30
    while trim.trims < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert trim.trims >= 2
