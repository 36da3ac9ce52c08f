"""Give freed heap back to the system now and then (glibc ``malloc_trim``).

The daemon allocates and frees numpy blocks at the sample rate from several threads; glibc
keeps freed memory in per-thread arenas, so RSS creeps although nothing is held (the 12-min
soak at 2 kHz: +2.6 MB after the warm-up, 2.2 MB of it returned by one ``malloc_trim``).
A daemon thread calls it every ``interval_s``; elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
from collections.abc import Callable


def _trim_function() -> Callable[[], int] | None:
    name = ctypes.util.find_library("c")
    try:
        fn = ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None
    if fn is None:
        return None
    fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
    return lambda: int(fn(0))


class MemoryTrim:
    def __init__(self, interval_s: float = 60.0) -> None:
        self.interval_s = float(interval_s)
        self.trims = 0
        self._fn = _trim_function()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def available(self) -> bool:
        return self._fn is not None

    def trim(self) -> None:
        if self._fn is not None:
            self._fn()
            self.trims += 1

    def start(self) -> None:
        if self._fn is None or self.interval_s <= 0:
            return
        self._thread = threading.Thread(target=self._run, name="benchd-memtrim", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.trim()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
