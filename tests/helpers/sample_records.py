"""Made-up sample records (``drivers.frames.SAMPLE_DTYPE``) with a known pattern, for the
sample-file tests and the writer process that test_samplefile kills (it imports only this)."""

from __future__ import annotations

import numpy as np

from drivers.frames import empty_samples


def make_records(start: int, n: int, rate: float = 100.0) -> np.ndarray:
    rec = empty_samples(n)
    seq = np.arange(start, start + n)
    rec["seq"] = seq
    rec["t_device"] = seq / rate
    rec["gyro"] = np.column_stack([seq * 1e-3, -seq * 2e-3, np.sin(seq)])
    rec["accel"] = np.column_stack([np.cos(seq), seq * 1e-4, -9.8 + 0 * seq])
    rec["valid"] = True
    return rec
