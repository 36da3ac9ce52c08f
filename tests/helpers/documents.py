"""Made-up documents in the project's formats, for tests that need one without a solve or a
static run: a benchd-result/1 result with a verdict (:func:`result_doc`), a certificate's
inputs (:func:`certificate_inputs`), a benchd-noise/1 report (:func:`noise_report_doc`)."""

from __future__ import annotations

import numpy as np

from solver.io.result import vector_to_cal_dict
from solver.model import PARAM_NAMES, Calibration
from solver.simulator import default_truth


def result_doc(verdict: str | None = "ok", undetermined: tuple[str, ...] = ()) -> dict:
    sigma = [1e-6] * 30
    for n in undetermined:
        sigma[PARAM_NAMES.index(n)] = None
    r = {
        "format": "benchd-result/1",
        "calibration": Calibration.nominal().to_dict(),
        "initial_calibration": Calibration.nominal().to_dict(),
        "sigma": vector_to_cal_dict([0.0 if s is None else s for s in sigma]),
        "chi2_dof": 1.1, "iterations": 2, "converged": True, "unobservable": [],
        "residuals": {"before": [{"file": "ds0001.csv", "attitude_arcsec": [10, 1, 1],
                                  "velocity_m_s": [0.1, 0, 0]}],
                      "after": [{"file": "ds0001.csv", "attitude_arcsec": [0.1, 0, 0],
                                 "velocity_m_s": [1e-4, 0, 0]}]},
        "parameters": [{"name": n, "unit": "", "initial": 0, "estimate": 0, "correction": 0,
                        "sigma": s, "determined": s is not None}
                       for n, s in zip(PARAM_NAMES, sigma, strict=True)],
    }
    for n in undetermined:  # the sigma CAL carries null in that slot (the contract)
        triad, key, axis = n.split(".")
        if key == "misalignment":
            r["sigma"][triad]["misalignment"][axis] = None
        else:
            r["sigma"][triad][key]["xyz".index(axis)] = None
    if verdict is not None:
        r["quality"] = {"verdict": verdict, "reasons": [] if verdict == "ok"
                        else ["16 directions are not observable"], "chi2_p_value": 0.3}
    return r


def certificate_inputs(seed=1):
    rng = np.random.default_rng(seed)
    truth = default_truth(rng)
    sigma = np.abs(rng.normal(size=30)) * 1e-6 + 1e-7
    result = {
        "format": "benchd-result/1",
        "calibration": truth.to_dict(),
        "sigma": vector_to_cal_dict(sigma),
        "initial_calibration": Calibration.nominal().to_dict(),
        "chi2_dof": 0.93,
        "iterations": 2,
        "converged": True,
        "unobservable": ["a rotation about the plate vertical is weakly observable"],
        "residuals": {
            "before": [{"file": f"ds{i}", "attitude_arcsec": [30.0 * i, 1, 2],
                        "velocity_m_s": [0.1, 0.2, 0.0]} for i in range(3)],
            "after": [{"file": f"ds{i}", "attitude_arcsec": [0.5, 0.1, 0.2],
                       "velocity_m_s": [0.001, 0.0, 0.002]} for i in range(3)],
        },
    }
    campaign = {
        "id": 7, "imu": {"serial": "SN<42>", "model": "FOG-Q"},
        "site": {"latitude_deg": 35.7, "longitude_deg": 51.4, "height_m": 1200.0},
        "sample_kind": "rate", "sample_rate_hz": 100.0,
        "plates": {"level": {"roll_deg": 0, "pitch_deg": 0, "yaw_deg": 0}},
        "noise": {"arw_deg_per_sqrt_h": 0.01}, "initial_calibration": result["initial_calibration"],
    }
    datasets = [{"name": f"ds{i}", "plate": "level", "state": "complete", "n_samples": 5600,
                 "sha256": f"{i:064x}", "measured_from": 1.7e9 + 100 * i,
                 "measured_to": 1.7e9 + 100 * i + 90,
                 "temperature": {"mean_c": 30.0 + i, "min_c": 29.5, "max_c": 33.0}}
                for i in range(3)]
    return truth, sigma, result, campaign, datasets


def noise_report_doc(arw=0.01, vrw=0.05, bi=(0.002, None, 0.003), rrw=None):
    return {"format": "benchd-noise/1", "source": "static run",
            "gyro": {"arw_deg_per_sqrt_h": [arw, arw * 0.9, arw * 0.8],
                     "bias_instability_deg_per_h": list(bi),
                     "rate_random_walk_deg_per_h_per_sqrt_h": rrw or [4.0, 4.0, 4.0]},
            "accel": {"vrw_m_per_s_per_sqrt_h": [vrw, vrw, vrw * 0.5],
                      "bias_instability_ug": [5.0, 6.0, 7.0],
                      "random_walk_m_per_s2_per_sqrt_s": [1e-4, 1e-4, 1e-4]},
            "upper_bounds": {"bias_instability_deg_per_h": [0.01, 0.02, 0.03]},
            "warnings": []}
