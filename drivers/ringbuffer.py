"""Preallocated sample ring: one writer thread, any number of independent reader cursors.

No lock on the hot path.  Samples are numbered by a monotonically increasing write count;
sample i lives in slot ``i % capacity``.  The writer first *announces* the end of the batch
it is about to write (``_head``), copies it in, then *publishes* it (``_count``).  A reader
copies the slots it wants (all below the published count) and afterwards reads the
announced head: any sample below ``head - capacity`` may have been overwritten while it was
being copied, so it is discarded and reported as lost.  A reader therefore never returns
wrong data: it gets an explicit overrun (``lost`` > 0) and continues from the oldest sample
that is still valid.  The only lock is a condition variable for :meth:`Reader.wait`, and the
writer touches it only when a reader is actually waiting.
"""

from __future__ import annotations

import threading
import time
from typing import NamedTuple

import numpy as np

from drivers.frames import SAMPLE_DTYPE

DEFAULT_CAPACITY = 1_200_000  # 10 minutes at 2 kHz


class ReadResult(NamedTuple):
    samples: np.ndarray
    lost: int  # samples overwritten before this reader got them (0: no overrun)


class Overrun(Exception):
    """Raised by ``Reader.read(strict=True)`` when samples were lost; carries the number
    lost and the valid samples read after the gap, so nothing valid is dropped."""

    def __init__(self, reader: str, lost: int, samples: np.ndarray) -> None:
        super().__init__(f"ring reader {reader!r} fell behind: {lost} samples overwritten")
        self.reader = reader
        self.lost = lost
        self.samples = samples


class RingBuffer:
    """``capacity`` samples of ``dtype`` (default :data:`drivers.frames.SAMPLE_DTYPE`)."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY, dtype: np.dtype = SAMPLE_DTYPE) -> None:
        if int(capacity) != capacity or capacity < 1:
            raise ValueError(f"ring capacity must be a positive integer, got {capacity!r}")
        self.capacity = int(capacity)
        self.dtype = np.dtype(dtype)
        self._buf = np.zeros(self.capacity, self.dtype)
        self._head = 0  # end of the batch being written (announced before the copy)
        self._count = 0  # samples fully written (published after the copy)
        self._closed = False
        self._cond = threading.Condition()
        self._waiters = 0
        self._readers: dict[str, Reader] = {}

    @property
    def count(self) -> int:
        """Samples written since creation."""
        return self._count

    @property
    def closed(self) -> bool:
        return self._closed

    def write(self, batch: np.ndarray) -> None:
        """Append samples (one writer thread only)."""
        if self._closed:
            raise RuntimeError("write to a closed ring buffer")
        b = np.asarray(batch)
        if b.dtype != self.dtype:
            raise TypeError(f"ring buffer holds {self.dtype}, got {b.dtype}")
        b = b.reshape(-1)
        n = b.size
        if n == 0:
            return
        start = self._count
        if n > self.capacity:  # only the newest `capacity` survive; the rest count as lost
            start += n - self.capacity
            b = b[n - self.capacity :]
            n = self.capacity
        end = start + n
        self._head = end
        i = start % self.capacity
        k = min(n, self.capacity - i)
        self._buf[i : i + k] = b[:k]
        if k < n:
            self._buf[: n - k] = b[k:]
        self._count = end
        if self._waiters:
            with self._cond:
                self._cond.notify_all()

    def close(self) -> None:
        """End of stream: waiting readers wake up; data written so far stays readable."""
        self._closed = True
        with self._cond:
            self._cond.notify_all()

    def reader(self, name: str, start: str = "latest") -> Reader:
        """A new cursor.  ``start``: "latest" (only samples written from now on) or "oldest"
        (everything still in the ring)."""
        if start not in ("latest", "oldest"):
            raise ValueError(f"reader start must be 'latest' or 'oldest', got {start!r}")
        if name in self._readers:
            raise ValueError(f"ring reader {name!r} already exists")
        pos = self._count if start == "latest" else max(0, self._count - self.capacity)
        r = Reader(self, name, pos)
        self._readers[name] = r
        return r

    def remove_reader(self, name: str) -> None:
        self._readers.pop(name, None)

    @property
    def readers(self) -> dict[str, Reader]:
        return dict(self._readers)

    def latest(self, n: int) -> np.ndarray:
        """Copy of the newest (up to) ``n`` samples, for snapshots; no cursor involved."""
        c = self._count
        lo = max(0, c - min(int(n), self.capacity))
        out, first = self._copy(lo, c)
        return out[first - lo :]

    def _copy(self, lo: int, hi: int) -> tuple[np.ndarray, int]:
        """Copy samples [lo, hi); returns (copy, first index of the copy that is valid)."""
        n = hi - lo
        out = np.empty(n, self.dtype)
        if n:
            i = lo % self.capacity
            k = min(n, self.capacity - i)
            out[:k] = self._buf[i : i + k]
            if k < n:
                out[k:] = self._buf[: n - k]
        safe = self._head - self.capacity  # read after the copy: anything below may be torn
        return out, max(lo, min(safe, hi))


class Reader:
    """An independent cursor into a :class:`RingBuffer` (use it from one thread)."""

    def __init__(self, ring: RingBuffer, name: str, pos: int) -> None:
        self.ring = ring
        self.name = name
        self.position = pos  # index of the next sample to read
        self.lost_total = 0

    @property
    def available(self) -> int:
        """Samples that can be read now (lost ones not included)."""
        c = self.ring._count
        return c - max(self.position, c - self.ring.capacity)

    def read(self, max_n: int | None = None, strict: bool = False) -> ReadResult:
        """Everything new (at most ``max_n``).  If the writer lapped this reader, ``lost``
        says how many samples it missed and reading resumes at the oldest valid one; with
        ``strict`` that raises :class:`Overrun` instead (carrying the samples)."""
        ring = self.ring
        c = ring._count
        pos = self.position
        lost = 0
        oldest = c - ring.capacity
        if pos < oldest:
            lost += oldest - pos
            pos = oldest
        hi = c if max_n is None else min(c, pos + max(0, int(max_n)))
        out, first = ring._copy(pos, hi)
        if first > pos:  # overwritten while we copied
            lost += first - pos
            out = out[first - pos :]
            pos = first
        self.position = pos + out.size
        self.lost_total += lost
        if strict and lost:
            raise Overrun(self.name, lost, out)
        return ReadResult(out, lost)

    def wait(self, timeout: float | None = None) -> bool:
        """Block until samples are available, the ring is closed, or ``timeout`` s pass.
        Returns True when samples are available."""
        if self.available:
            return True
        ring = self.ring
        deadline = None if timeout is None else time.monotonic() + timeout
        with ring._cond:
            ring._waiters += 1
            try:
                while not self.available and not ring._closed:
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0:
                        break
                    ring._cond.wait(remaining)
            finally:
                ring._waiters -= 1
        return self.available > 0
