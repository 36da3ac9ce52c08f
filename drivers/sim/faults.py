"""What a simulated device does to each sample, and the record of it.

:class:`Faults` are the faults a device injects (drops, corruption, duplicates, invalid
samples, garbage bytes, disconnects...); :class:`Record` keeps, per sample, exactly what the
device did with it (its fate: :data:`FATES`, duplicated, flagged invalid), bounded (fate runs
and sparse indices), so tests can account for every counter exactly.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass

import numpy as np

SENT, LOST, CORRUPT, DOWN, INCOMPLETE = 0, 1, 2, 3, 4
FATES = ("sent", "lost", "corrupt", "down", "incomplete")


@dataclass(frozen=True)
class Faults:
    """Fault injection, probabilities per sample (at most one fate per sample).

    lose          sample not sent (its counter is skipped)
    flip          one byte after the sync word XORed with a random non-zero value (serial);
                  one data bit flipped outside the counter (CAN) -> a CRC error
    drop_byte     one payload byte (after the sync word, before the CRC) removed (serial)
                  -> a CRC error
    duplicate     sample sent twice
    invalid       a valid bit cleared in the status word (delivered, flagged invalid)
    garbage       1..garbage_max random bytes (never the sync's first byte) before the frame
    drop_message  one of the sample's CAN messages not sent -> sample incomplete
    dup_message   one of the sample's CAN messages sent twice (the sample is still complete)
    jitter        emission time jitter, uniform in [0, jitter) sample periods (< 1)
    disconnects   (device time [s], duration [s]) of each disconnect (serial only)
    bus_errors    (sample index k, class bits, controller byte) of CAN error frames sent
                  right after sample k (CAN only; socketcan error classes, e.g. 0x40
                  bus-off, 0x04 controller with byte 0x10 error-passive)
    """

    lose: float = 0.0
    flip: float = 0.0
    drop_byte: float = 0.0
    duplicate: float = 0.0
    invalid: float = 0.0
    garbage: float = 0.0
    garbage_max: int = 16
    drop_message: float = 0.0
    dup_message: float = 0.0
    jitter: float = 0.0
    disconnects: tuple[tuple[float, float], ...] = ()
    bus_errors: tuple[tuple[int, int, int], ...] = ()

    def __post_init__(self) -> None:
        for name in ("lose", "flip", "drop_byte", "duplicate", "invalid", "garbage",
                     "drop_message", "dup_message"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"Faults.{name} must be a probability in [0, 1], got {p!r}")
        if not 0.0 <= self.jitter < 1.0:
            raise ValueError(f"Faults.jitter must be in [0, 1) sample periods, got {self.jitter}")
        if self.garbage_max < 1:
            raise ValueError("Faults.garbage_max must be >= 1")


class Record:
    """What the device did, per sample index (0-based, in emission order): ``fate`` (one of
    FATES), ``duplicated``, ``invalid`` (status bit cleared), ``garbage`` (bytes before it).

    Kept in bounded memory: fates as runs (start index, code) and the flags as the sparse
    indices where they are set, so a device emitting without faults holds a constant few
    hundred bytes however long it runs (``benchd serve`` on the simulated bench runs for
    days); memory grows only with the number of injected faults.  The per-sample arrays are
    rebuilt on demand (tests, the soak's final accounting).  Thread-safe: the emission
    thread adds while a test reads.
    """

    _COLUMNS = {"fate": np.int8, "duplicated": bool, "invalid": bool, "garbage": np.int64}

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.n = 0  # samples recorded
        self._run_start: list[int] = []  # fate runs: [start, next start) has _run_code
        self._run_code: list[int] = []
        self._sparse: dict[str, list[np.ndarray]] = {"duplicated": [], "invalid": []}
        self._garbage_at: list[np.ndarray] = []
        self._garbage_n: list[np.ndarray] = []
        self._counts = np.zeros(len(FATES), np.int64)
        self._dup_sent = 0
        self._invalid_sent = 0
        self._garbage_total = 0
        self.junk_bytes = 0  # bytes written that belong to no valid frame (garbage, corrupt)
        self.dup_messages = 0
        self.disconnects = 0
        self.error_frames = 0  # CAN error frames sent (Faults.bus_errors)
        self.undrained_bytes = 0  # bytes still unread when a disconnect closed the pty
        # (host monotonic time a write completed, samples emitted through it): when the data
        # really left the device.  A loaded host can make the device itself late; a test of
        # the driver's clock check compares with this, not with the nominal schedule.
        self.written: collections.deque[tuple[float, int]] = collections.deque(maxlen=8192)

    def add(self, fate: np.ndarray, dup: np.ndarray, invalid: np.ndarray,
            garbage: np.ndarray) -> None:
        fate = np.asarray(fate, np.int8).ravel()
        n = int(fate.size)
        if n == 0:
            return
        dup = np.broadcast_to(np.asarray(dup, bool), (n,))
        invalid = np.broadcast_to(np.asarray(invalid, bool), (n,))
        garbage = np.broadcast_to(np.asarray(garbage, np.int64), (n,))
        with self._lock:
            k0 = self.n
            change = np.flatnonzero(np.diff(fate)) + 1
            starts = np.concatenate(([0], change))
            for s in starts:
                code = int(fate[s])
                if self._run_code and self._run_code[-1] == code:
                    continue  # the previous run goes on
                self._run_start.append(k0 + int(s))
                self._run_code.append(code)
            self._counts += np.bincount(fate, minlength=len(FATES))[: len(FATES)]
            sent = fate == SENT
            for name, flags in (("duplicated", dup), ("invalid", invalid)):
                idx = np.flatnonzero(flags)
                if idx.size:
                    self._sparse[name].append(idx + k0)
            self._dup_sent += int(np.count_nonzero(dup & sent))
            self._invalid_sent += int(np.count_nonzero(invalid & sent))
            gi = np.flatnonzero(garbage)
            if gi.size:
                self._garbage_at.append(gi + k0)
                self._garbage_n.append(garbage[gi].copy())
                self._garbage_total += int(garbage[gi].sum())
            self.n = k0 + n

    def add_down(self, n: int) -> None:
        z = np.zeros(n, bool)
        self.add(np.full(n, DOWN), z, z, np.zeros(n, np.int64))

    def column(self, name: str) -> np.ndarray:
        with self._lock:
            n = self.n
            if name == "fate":
                out = np.zeros(n, np.int8)
                bounds = [*self._run_start[1:], n]
                for s, e, c in zip(self._run_start, bounds, self._run_code, strict=True):
                    out[s:e] = c
                return out
            if name == "garbage":
                out = np.zeros(n, np.int64)
                for i, v in zip(self._garbage_at, self._garbage_n, strict=True):
                    out[i] = v
                return out
            if name not in self._sparse:
                raise KeyError(f"Record has no column {name!r}; columns {list(self._COLUMNS)}")
            out = np.zeros(n, bool)
            for i in self._sparse[name]:
                out[i] = True
            return out

    def nbytes(self) -> int:
        """Memory the record holds (its runs and sparse indices), for the soak."""
        with self._lock:
            arrays = [*self._garbage_at, *self._garbage_n,
                      *(a for v in self._sparse.values() for a in v)]
            return (sum(a.nbytes + 112 for a in arrays)
                    + 2 * 36 * len(self._run_start))

    fate = property(lambda self: self.column("fate"))
    duplicated = property(lambda self: self.column("duplicated"))
    invalid = property(lambda self: self.column("invalid"))
    garbage = property(lambda self: self.column("garbage"))

    def summary(self) -> dict[str, int]:
        with self._lock:
            return {
                "samples": int(self.n),
                **{name: int(self._counts[code]) for code, name in enumerate(FATES)},
                "duplicated": int(sum(a.size for a in self._sparse["duplicated"])),
                "invalid_sent": int(self._invalid_sent),
                "garbage_bytes": int(self._garbage_total),
                "junk_bytes": self.junk_bytes,
                "dup_messages": self.dup_messages,
                "disconnects": self.disconnects,
            }
