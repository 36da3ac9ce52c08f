"""Serial driver through a real pty: exact accounting against what the simulated device did."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import serial

from drivers.base import DeviceError, DriverClosed
from drivers.clock_check import lower_envelope_slope
from drivers.frames import SAMPLE_DTYPE
from drivers.link import (
    Batch,
    ClockWarning,
    CrcErrors,
    LinkEvent,
    LinkLost,
    LinkRestored,
    SampleGap,
)
from drivers.serial_driver import SerialDriver
from drivers.sim.faults import CORRUPT, SENT, Faults
from drivers.sim.imu import SimulatedImu
from drivers.sim.serial_device import SimSerialDevice


def drain(drv, dev, limit_s: float = 120.0) -> np.ndarray:
    """Read until the device emitted its whole duration and nothing more arrives."""
    out = []
    end = time.monotonic() + limit_s
    quiet = 0
    while time.monotonic() < end:
        r = drv.read(timeout=0.1).rows
        dev.raise_error()
        if r.size:
            out.append(r)
            quiet = 0
        elif dev.finished.is_set():
            quiet += 1
            if quiet >= 3:
                break
    return np.concatenate(out) if out else np.zeros(0, SAMPLE_DTYPE)


def drain_pieces(drv, dev, limit_s: float = 60.0) -> list:
    """Every row block and link event the driver delivered, in stream order."""
    pieces: list = []
    end = time.monotonic() + limit_s
    quiet = 0
    while time.monotonic() < end and quiet < 3:
        b = drv.read(timeout=0.1)
        dev.raise_error()
        pieces += list(b.pieces())
        quiet = quiet + 1 if (not b.size and not b.events and dev.finished.is_set()) else 0
    return pieces


def run_fogq(faults: Faults, collect, *, speed: float, duration_s: float, seed: int):
    """A 1 kHz fogq device with ``faults`` read by the serial driver until it is done:
    (what ``collect(drv, dev)`` returned, the driver's counters, the device)."""
    dev = SimSerialDevice("fogq", rate_hz=1000.0, speed=speed, duration_s=duration_s,
                          faults=faults, seed=seed)
    with SerialDriver(dev.path, format="fogq", rate_hz=1000.0, speed=speed) as drv:
        dev.start()
        out = collect(drv, dev)
        c = drv.counters
    dev.close()
    return out, c, dev


def device_indices(rows: np.ndarray, fate: np.ndarray) -> np.ndarray:
    """Map unwrapped seq back to device sample indices (the tracker anchors at the first
    raw counter value)."""
    k_first = int(np.flatnonzero(fate == SENT)[0])
    return rows["seq"] + (k_first - k_first % 256)


def expected_gaps(fate: np.ndarray) -> tuple[int, int]:
    """(lost, gaps): non-sent samples between the first and last sent one, and their runs."""
    sent = np.flatnonzero(fate == SENT)
    inner = fate[sent[0] : sent[-1] + 1] != SENT
    runs = int(np.count_nonzero(np.diff(np.concatenate([[0], inner.astype(int)])) == 1))
    return int(np.count_nonzero(inner)), runs


def test_pty_kvh_60s_one_percent_corrupt_and_reconnect():
    faults = Faults(flip=0.005, drop_byte=0.005, disconnects=((30.0, 0.4),))
    seed = 11
    dev = SimSerialDevice("kvh1750", baud=921600, rate_hz=1000.0, speed=4.0, duration_s=60.0,
                          faults=faults, seed=seed)
    drv = SerialDriver(dev.path, format="kvh1750", baud=921600, rate_hz=1000.0, speed=4.0,
                       drift_limit_ppm=20000.0)
    try:
        dev.start()
        rows = drain(drv, dev)
        c = drv.counters
        rec = dev.record
        fate = rec.fate
        assert fate.size == 60000
        assert rec.undrained_bytes == 0 and rec.disconnects == 1

        # every clean frame exactly once, in order, nothing else
        k = device_indices(rows, fate)
        np.testing.assert_array_equal(k, np.flatnonzero(fate == SENT))
        # the outage (0.4 s + the device's settle after the reopen) spans several wraps of
        # the 8-bit counter: host time resolved them exactly
        assert np.diff(k).max() > 3 * 256
        n_corrupt = int(np.count_nonzero(fate == CORRUPT))
        assert 450 < n_corrupt < 750  # ~1 % of 60000
        assert c.crc_errors == n_corrupt
        lost, gaps = expected_gaps(fate)
        assert c.lost == lost and c.gaps == gaps
        assert c.frames == rows.size == int(np.count_nonzero(fate == SENT))
        assert c.duplicates == 0 and c.invalid == 0 and c.reconnects == 1
        assert c.bytes_skipped == rec.junk_bytes

        # the data are the simulated IMU's (float32 on the wire), device time from the counter
        g, a = SimulatedImu(sample_kind="rate", rate_hz=1000.0, seed=seed).generate(60000)
        np.testing.assert_array_equal(rows["gyro"], g[k].astype(np.float32))
        np.testing.assert_allclose(rows["accel"], a[k], rtol=1e-6)
        np.testing.assert_allclose(np.diff(rows["t_device"]), np.diff(k) / 1000.0)
        assert np.all(rows["valid"]) and np.all(np.diff(rows["t_host"]) >= 0)

        # host clock agrees with the data's real arrival within the min-filter's resolution
        truth = arrival_drift_ppm(dev, 4000.0, drv._clock._minima[0][0])
        if nominal_schedule_kept(dev):
            assert abs(truth) < 2000.0, truth
        assert drv.drift_ppm is not None and abs(drv.drift_ppm - truth) < 20000
    finally:
        drv.close()
        dev.close()
    assert not any(t.is_alive() for t in drv._threads)


def test_outage_and_crc_errors_arrive_in_the_stream_where_they_happened():
    faults = Faults(flip=0.01, disconnects=((1.5, 0.3),))
    # 10.5 s of device time after the outage (2.6 s of wall time): the re-open and the settle
    # before the device sends again fit in it on a loaded host (at 2.5 s, once nothing did).
    pieces, c, dev = run_fogq(faults, drain_pieces, speed=4.0, duration_s=12.0, seed=8)
    fate = dev.record.fate
    link = [p for p in pieces if isinstance(p, LinkLost | LinkRestored)]
    assert [type(p) for p in link] == [LinkLost, LinkRestored]
    lost, back = link
    assert dev.path in lost.reason and "failed" in lost.reason and back.reconnects == 1
    i, j = (next(k for k, p in enumerate(pieces) if p is ev) for ev in (lost, back))
    assert j > i and all(isinstance(p, CrcErrors) for p in pieces[i + 1:j])
    rows = [p for p in pieces if isinstance(p, np.ndarray)]
    before = np.concatenate([p for p in pieces[:i] if isinstance(p, np.ndarray)])
    after = np.concatenate([p for p in pieces[j:] if isinstance(p, np.ndarray)])
    # fogq's 32-bit counter: seq is the device sample index.  The outage falls exactly
    # between the last sample before the pull (1499) and the first one after the re-open.
    assert before["seq"][-1] == 1499 and fate[1500] != SENT
    assert after["seq"][0] == 1500 + np.flatnonzero(fate[1500:] == SENT)[0]
    assert np.concatenate(rows).size == np.count_nonzero(fate == SENT)
    # Every CRC error is reported once, in the stream, and matches the counter exactly.
    crc = sum(p.count for p in pieces if isinstance(p, CrcErrors))
    assert crc == c.crc_errors == np.count_nonzero(fate == CORRUPT) > 10
    assert not any(isinstance(p, ClockWarning) for p in pieces)  # speed 4: not judged


def test_batch_pieces_interleave_rows_and_events_in_order():
    rows = np.zeros(5, SAMPLE_DTYPE)
    rows["seq"] = np.arange(5)
    b = Batch(rows, (LinkLost(at=0, reason="x"), CrcErrors(at=3, count=2),
                     LinkRestored(at=3, reconnects=1), CrcErrors(at=5, count=1)))
    out = list(b.pieces())
    kinds = [type(p).__name__ if isinstance(p, LinkEvent) else p["seq"].tolist() for p in out]
    assert kinds == ["LinkLost", [0, 1, 2], "CrcErrors", "LinkRestored", [3, 4], "CrcErrors"]
    assert len(b) == b.size == 5 and list(Batch().pieces()) == []


def test_a_real_time_clock_off_by_38000_ppm_warns_in_the_stream():
    dev = SimSerialDevice("kvh1750", rate_hz=1000.0, speed=1.0, duration_s=3.0,
                          rate_error_ppm=-38000.0, seed=2)
    with SerialDriver(dev.path, rate_hz=1000.0, clock_window_s=0.25, clock_span_s=1.5) as drv:
        dev.start()
        pieces = drain_pieces(drv, dev)
        drift = drv.drift_ppm
        since = drv._clock._minima[0][0]
    dev.close()
    warnings = [p for p in pieces if isinstance(p, ClockWarning)]
    assert warnings and drift is not None
    truth = arrival_drift_ppm(dev, 1000.0, since)
    if nominal_schedule_kept(dev):
        assert abs(truth - (-38000.0)) < 2000.0, truth
    assert all(abs(w.drift_ppm) > 500.0 and w.limit_ppm == 500.0 for w in warnings)
    rows = np.concatenate([p for p in pieces if isinstance(p, np.ndarray)])
    starved = latency_floor_spread_ppm(dev, rows, since, 0.25)
    assert warnings[-1].drift_ppm == drift
    assert abs(drift - truth) < 5000.0 + starved, (drift, truth, starved)


def test_faults_exact_accounting_duplicates_garbage_invalid_lost():
    faults = Faults(lose=0.01, duplicate=0.01, invalid=0.02, garbage=0.02, flip=0.005,
                    jitter=0.5)
    rows, c, dev = run_fogq(faults, drain, speed=5.0, duration_s=8.0, seed=5)
    rec = dev.record
    fate = rec.fate
    sent = np.flatnonzero(fate == SENT)
    # fogq has a 32-bit counter: unwrapped seq is the device index itself
    np.testing.assert_array_equal(rows["seq"], sent)
    lost, gaps = expected_gaps(fate)
    assert (c.lost, c.gaps) == (lost, gaps)
    assert c.duplicates == int(np.count_nonzero(rec.duplicated)) > 0
    assert c.invalid == int(np.count_nonzero(rec.invalid[sent])) > 0
    np.testing.assert_array_equal(~rows["valid"], rec.invalid[sent])
    assert c.crc_errors == int(np.count_nonzero(fate == CORRUPT))
    assert c.bytes_skipped == rec.junk_bytes > int(rec.garbage.sum()) > 0
    assert c.frames == sent.size + c.duplicates


def arrival_drift_ppm(dev: SimSerialDevice, host_rate_hz: float, since: float) -> float:
    """The drift of the data as it really left the simulated device (its write log): on a
    loaded host the device thread itself falls behind its schedule, and then the link's
    data do arrive slower than the device's clock says; the driver must report that."""
    w = np.array([x for x in dev.record.written if x[0] >= since])
    return -lower_envelope_slope(w[:, 0], w[:, 0] - w[:, 1] / host_rate_hz) * 1e6


def latency_floor_spread_ppm(dev: SimSerialDevice, rows: np.ndarray, since: float,
                             window_s: float) -> float:
    """How far the reader's best latency moved across the clock windows since ``since``, in
    ppm of the span: (max - min) over windows of the smallest ``t_host`` - write time.  The
    driver sees the device's clock only through arrival times, so on a host that starves the
    reader for whole windows its estimate may be off by up to this (a 1.5 s span at a load
    average of 16 gave -16,000 and -75,000 ppm for a true -37,500), and on a quiet host this
    is near 0 and the 5,000 ppm bar alone applies."""
    w = np.array(dev.record.written)
    k = device_indices(rows, dev.record.fate)
    i = np.searchsorted(w[:, 1], k, side="right")  # the write that carried sample k
    ok = (i < len(w)) & (rows["t_host"] >= since)
    t = rows["t_host"][ok]
    lat = t - w[i[ok], 0]
    bins = ((t - t[0]) // window_s).astype(int)
    floors = [float(lat[bins == b].min()) for b in np.unique(bins)]
    return (max(floors) - min(floors)) / (t[-1] - t[0]) * 1e6


def nominal_schedule_kept(dev: SimSerialDevice, within_s: float = 0.02) -> bool:
    w = np.array(dev.record.written)
    late = (w[:, 0] - dev._t0) - w[:, 1] / dev.true_rate_hz / dev.speed
    return bool(late.max() < within_s)


def test_sample_gaps_arrive_in_the_stream_where_the_counter_jumped():
    """Each counter jump is one SampleGap event, placed before the row after it, carrying
    the samples lost there: the events add up to the driver's gaps and lost counters, so a
    consumer counts them instead of recounting from seq."""
    faults = Faults(lose=0.01, duplicate=0.01, flip=0.005)
    pieces, c, dev = run_fogq(faults, drain_pieces, speed=5.0, duration_s=4.0, seed=8)
    gaps = [p for p in pieces if isinstance(p, SampleGap)]
    lost, runs = expected_gaps(dev.record.fate)
    assert len(gaps) == c.gaps == runs > 5 and sum(g.lost for g in gaps) == c.lost == lost
    prev = None  # the last row before each event, the first row after it
    for i, p in enumerate(pieces):
        if isinstance(p, np.ndarray):
            prev = p[-1]
        elif isinstance(p, SampleGap):
            nxt = next(q for q in pieces[i:] if isinstance(q, np.ndarray))[0]
            assert prev is not None and nxt["seq"] - prev["seq"] == p.lost + 1


def test_drift_flag_for_a_962_hz_sync():
    # The KVH field report: configured 1000 Hz, internal sync at 962 Hz.
    dev = SimSerialDevice("kvh1750", rate_hz=1000.0, speed=4.0, duration_s=20.0,
                          rate_error_ppm=-38000.0, seed=2)
    with SerialDriver(dev.path, rate_hz=1000.0, speed=4.0, clock_window_s=0.25,
                      clock_span_s=2.5) as drv:
        dev.start()
        rows = drain(drv, dev)
        d, rate = drv.drift_ppm, drv.measured_rate_hz
        flag = drv.drift_flag
        since = drv._clock._minima[0][0]
    dev.close()
    assert d is not None and rate is not None
    assert flag
    truth = arrival_drift_ppm(dev, 4000.0, since)
    if nominal_schedule_kept(dev):
        assert abs(truth - (-38000.0)) < 2000.0, truth
    starved = latency_floor_spread_ppm(dev, rows, since, 0.25)
    assert abs(d - truth) < 5000.0 + starved, (d, truth, starved)
    assert abs(rate - 1000.0 * (1 + truth * 1e-6)) < 5.0 + 1e-3 * starved


def test_close_never_races_a_blocked_read():
    dev = SimSerialDevice("kvh1750", speed=1.0)  # never started: the read blocks
    drv = SerialDriver(dev.path)
    result: list[object] = []

    def reader() -> None:
        result.append(drv.read(timeout=None))

    t = threading.Thread(target=reader)
    t.start()
    time.sleep(0.3)
    assert t.is_alive()  # really blocked
    t0 = time.monotonic()
    drv.close()
    t.join(timeout=2.0)
    assert not t.is_alive() and time.monotonic() - t0 < 2.0
    assert isinstance(result[0], Batch) and result[0].size == 0 and not result[0].events
    assert not any(th.is_alive() for th in drv._threads)
    drv.close()  # idempotent
    with pytest.raises(DriverClosed, match="closed"):
        drv.read(0.1)
    dev.close()


def test_timeout_returns_empty_without_raising():
    dev = SimSerialDevice("kvh1750")
    with SerialDriver(dev.path) as drv:
        t0 = time.monotonic()
        r = drv.read(timeout=0.2).rows
        assert r.size == 0 and r.dtype == SAMPLE_DTYPE
        assert 0.15 < time.monotonic() - t0 < 1.0
    dev.close()


def test_link_failure_without_reconnect_is_raised_from_read():
    # The cable is pulled once samples have arrived (from the device's decided frontier):
    # pulled at a fixed 0.5 s of device time, a loaded host once had the device start later
    # than that after the port's settle, and nothing at all was sent before the cut.
    dev = SimSerialDevice("kvh1750", speed=2.0)
    drv = SerialDriver(dev.path, speed=2.0, reconnect=False)
    dev.start()
    got = 0
    end = time.monotonic() + 60
    while not got and time.monotonic() < end:
        got += drv.read(timeout=0.1).size
    assert got > 0, "no sample arrived within 60 s"
    dev.schedule_disconnect(0.25, 30.0)
    with pytest.raises(DeviceError, match="read from .* failed") as ei:
        end = time.monotonic() + 60
        while time.monotonic() < end:
            got += drv.read(timeout=0.1).size
    assert isinstance(ei.value.__cause__, serial.SerialException)
    # Every sample sent before the cut was delivered before the error was raised.
    assert got == np.count_nonzero(dev.record.fate == SENT) > 0
    drv.close()
    dev.close()


def test_open_errors_name_the_port():
    with pytest.raises(DeviceError, match="/nonexistent/ttyX"):
        SerialDriver("/nonexistent/ttyX")
    dev = SimSerialDevice("kvh1750")
    with SerialDriver(dev.path):
        with pytest.raises(DeviceError, match="cannot open"):
            SerialDriver(dev.path)  # exclusive open
    dev.close()


def test_baud_must_carry_the_rate():
    with pytest.raises(ValueError, match="baud=115200 cannot carry"):
        SimSerialDevice("kvh1750", baud=115200, rate_hz=1000.0)


def test_close_while_reconnecting_to_a_vanished_device():
    dev = SimSerialDevice("kvh1750", speed=2.0, faults=Faults(disconnects=((0.3, 60.0),)))
    drv = SerialDriver(dev.path, speed=2.0)
    dev.start()
    end = time.monotonic() + 5
    while drv.connected and time.monotonic() < end:
        drv.read(timeout=0.05)
    assert not drv.connected  # the device vanished; the receive thread is backing off
    while drv.read(timeout=0.2).size:  # what arrived before the outage; never an error
        pass
    assert not drv.connected and drv.counters.reconnects == 0
    t0 = time.monotonic()
    drv.close()
    assert time.monotonic() - t0 < 1.0
    assert not any(t.is_alive() for t in drv._threads)
    dev.close()
