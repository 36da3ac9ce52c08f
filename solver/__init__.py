"""benchd solver: systematic plate-to-plate IMU calibration (Rahimi & Nikkhah, NAVIGATION 2020).

Pure functions on numpy arrays and small frozen result objects: no files, clocks or threads.

Conventions (stated once, used everywhere in the project)
---------------------------------------------------------
Frames
    n   local navigation frame, North-East-Down (NED), fixed to the Earth at the bench site.
    b   body frame of the IMU, defined by its mechanical reference (the alignment plate).
    i, e  inertial and Earth frames; the bench is stationary so the transport rate is zero.
Rotations
    ``C_nb`` is the direction-cosine matrix that maps body vectors to navigation vectors,
    ``x_n = C_nb @ x_b``.  Plate poses are roll/pitch/yaw in degrees with
    ``C_nb = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
    Attitude errors are small rotation vectors in n: a navigated attitude ``C_nav`` relates to
    a reference ``C_ref`` as ``C_nav = exp([psi x]) @ C_ref``.  ``skew(v) @ x == cross(v, x)``.
Units
    SI inside (rad, rad/s, m/s^2, m, s).  Human units (ppm, arcsec, deg/h, ug, mm, ppm per
    rad/s) appear only in reports and at the edges (see :mod:`solver.units`).
Samples
    ``rate`` kind: sample j is angular rate [rad/s] and specific force [m/s^2] at time t_j.
    ``increment`` kind: sample j is delta-angle [rad] and delta-velocity [m/s] integrated over
    (t_{j-1}, t_j]; t_0 is the start of the dataset, samples are uniformly spaced by 1/rate.
Calibration parameters
    30 numbers, ordered as paper Eq 8 then Eq 5 (full vector Eq 26):
    gyro rows i = x, y, z: [M_i1, M_i2, M_i3, bias_i, e_i], then accel rows the same with the
    lever-arm term r_i in place of e_i.  See :mod:`solver.model`.

Python API (docs/solver.md, "The Python API")
---------------------------------------------
``read_campaign(dir)`` -> :class:`~solver.campaign.Campaign`; ``solve(campaign, options)``
-> :class:`~solver.result.SolveResult` (finished: every section of the result file);
``write_result(path, result)``, ``read_result(path)`` -> the same ``SolveResult``.  They
are imported when first used, so ``import solver`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

from solver.model import PARAM_NAMES, Calibration

if TYPE_CHECKING:
    from solver.estimator import SolveOptions, solve
    from solver.io.campaign import read_campaign
    from solver.io.result import read_result, write_result
    from solver.result import SolveResult

__all__ = ["PARAM_NAMES", "Calibration", "SolveOptions", "SolveResult", "read_campaign",
           "read_result", "solve", "write_result"]

# name -> the module that defines it (PEP 562 lazy attributes)
_LAZY = {
    "read_campaign": "solver.io.campaign",
    "solve": "solver.estimator",
    "SolveOptions": "solver.estimator",
    "SolveResult": "solver.result",
    "read_result": "solver.io.result",
    "write_result": "solver.io.result",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'solver' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value  # the next look-up is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
