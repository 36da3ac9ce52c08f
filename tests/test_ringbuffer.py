"""Ring buffer: independent cursors, explicit overruns with exact counts, never wrong data."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from drivers.frames import SAMPLE_DTYPE, empty_samples
from drivers.ringbuffer import DEFAULT_CAPACITY, Overrun, RingBuffer


def batch(start: int, n: int) -> np.ndarray:
    """Samples numbered start..start+n-1; every field derives from the number."""
    b = empty_samples(n)
    s = np.arange(start, start + n)
    b["seq"] = s
    b["t_device"] = s * 1e-3
    b["gyro"] = s[:, None] * np.array([1.0, -1.0, 0.5])
    b["accel"] = s[:, None] * 2.0
    b["status"] = s % 65536
    return b


def consistent(samples: np.ndarray) -> bool:
    s = samples["seq"]
    return bool(
        np.all(samples["gyro"] == s[:, None] * np.array([1.0, -1.0, 0.5]))
        and np.all(samples["accel"] == s[:, None] * 2.0)
        and np.all(samples["t_device"] == s * 1e-3)
    )


def test_default_capacity_holds_ten_minutes_at_2khz():
    assert DEFAULT_CAPACITY >= 10 * 60 * 2000


def test_readers_are_independent_and_start_where_asked():
    rb = RingBuffer(100)
    rb.write(batch(0, 10))
    old = rb.reader("recorder", start="oldest")
    new = rb.reader("live")
    rb.write(batch(10, 5))
    a, lost_a = old.read()
    b, lost_b = new.read()
    assert a["seq"].tolist() == list(range(15)) and lost_a == 0
    assert b["seq"].tolist() == list(range(10, 15)) and lost_b == 0
    assert old.read().samples.size == 0 and new.available == 0
    rb.write(batch(15, 30))  # wraps nothing yet; max_n splits reads
    parts = [old.read(max_n=7) for _ in range(5)]
    assert np.concatenate([p.samples for p in parts])["seq"].tolist() == list(range(15, 45))
    assert old.available == 0 and new.available == 30


def test_overrun_reports_exact_loss_and_resumes_at_oldest():
    rb = RingBuffer(10)
    r = rb.reader("slow")
    rb.write(batch(0, 7))
    rb.write(batch(7, 18))  # 25 written, ring keeps 15..24
    assert r.available == 10
    s, lost = r.read()
    assert lost == 15 and s["seq"].tolist() == list(range(15, 25)) and consistent(s)
    assert r.lost_total == 15
    rb.write(batch(25, 3))
    s, lost = r.read()
    assert lost == 0 and s["seq"].tolist() == [25, 26, 27]


def test_batch_larger_than_capacity_keeps_newest():
    rb = RingBuffer(8)
    r = rb.reader("x")
    rb.write(batch(0, 20))
    s, lost = r.read()
    assert lost == 12 and s["seq"].tolist() == list(range(12, 20))
    assert rb.count == 20
    assert rb.latest(3)["seq"].tolist() == [17, 18, 19]
    assert rb.latest(100)["seq"].tolist() == list(range(12, 20))


def test_strict_read_raises_overrun_with_the_valid_samples():
    rb = RingBuffer(4)
    r = rb.reader("strict")
    rb.write(batch(0, 6))
    with pytest.raises(Overrun, match="'strict' fell behind: 2 samples") as ei:
        r.read(strict=True)
    assert ei.value.lost == 2 and ei.value.samples["seq"].tolist() == [2, 3, 4, 5]
    assert r.read().samples.size == 0  # the carried samples were consumed


class LappingRing(RingBuffer):
    """Makes the writer lap the ring exactly while a reader is copying: the reader reads
    ``_head`` right after its copy, and this ring performs a pending write just before."""

    pending: np.ndarray | None = None

    @property
    def _head(self) -> int:
        if self.pending is not None:
            b, self.pending = self.pending, None
            self.write(b)
        return self.__dict__["_h"]

    @_head.setter
    def _head(self, v: int) -> None:
        self.__dict__["_h"] = v


def test_samples_overwritten_during_the_copy_are_discarded_and_counted():
    rb = LappingRing(10)
    r = rb.reader("r")
    rb.write(batch(0, 10))
    rb.pending = batch(10, 4)  # will overwrite slots of samples 0..3 mid-read
    s, lost = r.read()
    assert lost == 4 and s["seq"].tolist() == list(range(4, 10)) and consistent(s)
    s, lost = r.read()
    assert lost == 0 and s["seq"].tolist() == [10, 11, 12, 13]


def test_wait_times_out_wakes_on_write_and_on_close():
    rb = RingBuffer(16)
    r = rb.reader("w")
    t0 = time.monotonic()
    assert r.wait(0.05) is False
    assert time.monotonic() - t0 >= 0.045
    threading.Timer(0.05, lambda: rb.write(batch(0, 1))).start()
    t0 = time.monotonic()
    assert r.wait(5.0) is True
    assert time.monotonic() - t0 < 2.0
    r.read()
    threading.Timer(0.05, rb.close).start()
    assert r.wait(5.0) is False and rb.closed
    with pytest.raises(RuntimeError, match="closed"):
        rb.write(batch(1, 1))


def test_bad_use_is_rejected():
    with pytest.raises(ValueError, match="capacity"):
        RingBuffer(0)
    rb = RingBuffer(4)
    with pytest.raises(TypeError, match="holds"):
        rb.write(np.zeros(3))
    rb.reader("a")
    with pytest.raises(ValueError, match="already exists"):
        rb.reader("a")
    with pytest.raises(ValueError, match="latest"):
        rb.reader("b", start="middle")
    rb.remove_reader("a")
    assert "a" not in rb.readers


def test_concurrent_writer_and_readers_never_see_wrong_data():
    cap, total = 4096, 300_000
    rb = RingBuffer(cap)
    readers = {name: rb.reader(name, start="oldest") for name in ("fast", "slow", "waiter")}
    results: dict[str, tuple[int, int, bool]] = {}

    def consume(name: str, pause: float) -> None:
        r = readers[name]
        expect, got, ok = 0, 0, True
        while True:
            if name == "waiter":
                r.wait(0.5)
            s, lost = r.read(max_n=3000)
            expect += lost
            if s.size:
                ok &= int(s["seq"][0]) == expect
                ok &= bool(np.all(np.diff(s["seq"]) == 1)) and consistent(s)
                expect = int(s["seq"][-1]) + 1
                got += s.size
            elif lost == 0 and rb.closed and r.available == 0:
                break
            if pause:
                time.sleep(pause)
        results[name] = (got, r.lost_total, ok)

    threads = [threading.Thread(target=consume, args=(n, p))
               for n, p in (("fast", 0.0), ("slow", 0.002), ("waiter", 0.0))]
    for t in threads:
        t.start()
    rng = np.random.default_rng(0)
    n = 0
    while n < total:
        k = int(rng.integers(1, 900))
        rb.write(batch(n, k))
        n += k
    rb.close()
    for t in threads:
        t.join(30)
        assert not t.is_alive()
    for name, (got, lost, ok) in results.items():
        assert ok, name
        assert got + lost == n, name
    assert results["slow"][1] > 0  # the slow reader really was lapped


def test_write_is_cheap_at_acquisition_batch_sizes():
    rb = RingBuffer()
    b = batch(0, 20)
    assert rb.capacity == DEFAULT_CAPACITY and rb.dtype == SAMPLE_DTYPE
    t0 = time.perf_counter()
    for _ in range(2000):
        rb.write(b)
    per_write = (time.perf_counter() - t0) / 2000
    assert per_write < 200e-6  # 20-sample batches at 2 kHz: 100 writes/s, far below 1 % CPU
