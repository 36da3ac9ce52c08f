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
"""

from solver.model import PARAM_NAMES, Calibration

__all__ = ["Calibration", "PARAM_NAMES"]
