"""Inputs for the storage tests (test_storage, test_storage_postgres, test_solve_queue):
``spec()``, a campaign spec as ``Storage.create_campaign`` takes it."""

from __future__ import annotations

from solver.model import Calibration


def spec(serial: str = "SN-1") -> dict:
    return {
        "name": "first campaign",
        "imu": {"serial": serial, "model": "FOG-Q"},
        "site": {"latitude_deg": 45.0, "longitude_deg": 7.5, "height_m": 250.0},
        "sample_kind": "rate",
        "sample_rate_hz": 100.0,
        "plates": {"level": {"roll_deg": 0, "pitch_deg": 0, "yaw_deg": 0},
                   "side": {"roll_deg": 90, "pitch_deg": 0, "yaw_deg": 0}},
        "noise": {"arw_deg_per_sqrt_h": 0.01, "vrw_m_per_s_per_sqrt_h": 0.05,
                  "plate_repeatability_arcsec": 1.0},
        "initial_calibration": Calibration.nominal().to_dict(),
        "operator_note": "extra keys are kept",
    }
