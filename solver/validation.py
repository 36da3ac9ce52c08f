"""Validation of a calibration (paper section 6, Fig 10-11).

Navigating a dataset that starts on the plate and never translates, any velocity is error:
the velocity-error curve with the initial and with the estimated parameters shows what the
calibration bought.  In the rest windows of a dataset, the mean |f| must equal local gravity
and the mean |w| Earth rate.  :class:`ValidationStep` is the solve's last step: both on the
campaign's longest dataset, the result's ``validation`` section.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.campaign import Dataset
from solver.earth import OMEGA_IE, Site
from solver.model import Calibration
from solver.plates import Plate
from solver.result_sections import StaticCheckRecord, ValidationRun, ValidationSection
from solver.strapdown import navigate, prepare
from solver.units import DEG_PER_H, UG


@dataclass(frozen=True)
class VelocityCurve:
    t: np.ndarray  # (k,) s
    velocity: np.ndarray  # (k, 3) NED m/s
    speed: np.ndarray  # (k,) m/s

    @property
    def max_speed(self) -> float:
        return float(self.speed.max())

    @property
    def end_speed(self) -> float:
        return float(self.speed[-1])


@dataclass(frozen=True)
class Validation:
    name: str
    before: VelocityCurve  # with the initial calibration
    after: VelocityCurve  # with the estimated calibration
    truth: VelocityCurve | None  # with the true calibration (simulations only): the floor

    @property
    def improvement(self) -> float:
        """End speed after / before (the paper reports ~15 %)."""
        return self.after.end_speed / max(self.before.end_speed, 1e-300)


@dataclass(frozen=True)
class StaticCheck:
    window_s: tuple[float, float]
    mean_f: float  # |mean calibrated specific force| [m/s^2]
    gravity: float  # local normal gravity [m/s^2]
    mean_w: float  # |mean calibrated rate| [rad/s]
    earth_rate: float  # [rad/s]

    @property
    def f_error_ug(self) -> float:
        return (self.mean_f - self.gravity) / UG

    @property
    def w_error_deg_h(self) -> float:
        return (self.mean_w - self.earth_rate) / DEG_PER_H


def velocity_curve(
    ds: Dataset, cal: Calibration, C0: np.ndarray, site: Site, max_points: int = 2000
) -> VelocityCurve:
    """Velocity error along ``ds`` navigated with ``cal`` from ``C0``, decimated for plots."""
    nav = navigate(ds, cal, C0, site, keep_trace=True, prepared=prepare(ds, site))
    assert nav.v_t is not None and nav.v is not None  # kept: keep_trace
    step = max(1, int(np.ceil(nav.v_t.size / max_points)))
    idx = np.unique(np.r_[np.arange(0, nav.v_t.size, step), nav.v_t.size - 1])
    v = nav.v[idx]
    return VelocityCurve(nav.v_t[idx], v, np.linalg.norm(v, axis=1))


def validate(
    ds: Dataset,
    C0: np.ndarray,
    site: Site,
    initial: Calibration,
    estimated: Calibration,
    truth: Calibration | None = None,
    max_points: int = 2000,
) -> Validation:
    return Validation(
        ds.name,
        velocity_curve(ds, initial, C0, site, max_points),
        velocity_curve(ds, estimated, C0, site, max_points),
        None if truth is None else velocity_curve(ds, truth, C0, site, max_points),
    )


def static_checks(
    ds: Dataset, cal: Calibration, site: Site, window_s: float = 5.0
) -> tuple[StaticCheck, StaticCheck]:
    """Checks over the first and last ``window_s`` seconds (the IMU locked on its plate)."""
    n_win = int(round(window_s * ds.rate_hz))
    if n_win < 1 or 2 * n_win > ds.n:
        raise ValueError(f"{ds.name}: window of {window_s} s does not fit twice in the dataset")
    w_c, f_c = cal.apply(ds.gyro, ds.accel, ds.sample_kind, ds.dt)
    if ds.sample_kind == "increment":
        w_c, f_c = w_c / ds.dt, f_c / ds.dt
    out = []
    for sl, span in ((slice(0, n_win), (0.0, window_s)),
                     (slice(ds.n - n_win, ds.n), (ds.duration - window_s, ds.duration))):
        out.append(StaticCheck(
            span,
            float(np.linalg.norm(f_c[sl].mean(axis=0))),
            site.gravity,
            float(np.linalg.norm(w_c[sl].mean(axis=0))),
            OMEGA_IE,
        ))
    return out[0], out[1]


# --- the solve's validation step ----------------------------------------------------------
VALIDATION_POINTS = 500  # points of the result file's velocity-error curves


@dataclass(frozen=True)
class ValidationStep:
    """The validation step of a solve, a :data:`solver.dataset_terms.Task` run on the
    campaign's longest dataset: its velocity-error curve navigated with the initial and
    with the estimated calibration, and the static checks of its rests (mean |f| - g in
    ug, mean |w| - Earth rate in deg/h)."""

    initial: Calibration
    estimated: Calibration
    max_points: int = VALIDATION_POINTS

    def __call__(self, index: int, ds: Dataset, plate: Plate, site: Site) -> ValidationSection:
        runs = []
        t = np.zeros(0)
        for cal in (self.initial, self.estimated):
            curve = velocity_curve(ds, cal, plate.C_nb, site, self.max_points)
            checks = tuple(StaticCheckRecord(tuple(c.window_s), c.f_error_ug, c.w_error_deg_h)
                           for c in static_checks(ds, cal, site))
            runs.append(ValidationRun(tuple(curve.speed.tolist()), curve.max_speed, checks))
            t = curve.t
        return ValidationSection(ds.name, tuple(t.tolist()), runs[0], runs[1])
