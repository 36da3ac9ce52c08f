"""Truth motion of the IMU as analytic, vectorized functions of time.

A motion is a sequence of segments.  Segment k has a duration T and, for local time
tau in [0, T], a relative rotation R(tau) and the body rate w(tau) with

    dR/dtau = R [w x]        (body frame: right multiplication),

so that ``C_nb(t) = C_k @ R(tau)`` where ``C_k`` is the attitude at the end of segment k-1
(the trajectory's ``C_start`` for k = 0).  Rotations are about the IMU measurement point, so
there is no translational acceleration.  Everything is closed-form (no numerical
differentiation): the truth must be exact to ~1e-12 because the navigation under test has to
close to 1e-3 arcsec.

Segments: :class:`Rest`, :class:`Rotate` (smooth profile, zero rate and zero angular
acceleration at both ends), :func:`Turns` (whole turns), :class:`Sea` (paper Eq 30, optionally
windowed so it starts and ends at R = I).  Flip-and-hold and compound rotations are plain
sequences, e.g. ``(Rotate("x", pi, 8), Rest(24), Rotate("x", -pi, 8))``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.rotation import exp_so3

TWO_PI = 2.0 * np.pi
_AXIS_NAMES = {"x": 0, "y": 1, "z": 2}


def parse_axis(axis: str | Sequence[float] | np.ndarray) -> np.ndarray:
    """Unit body axis from ``'x'``, ``'-y'``, ``'+z'`` or a 3-vector (normalized)."""
    if isinstance(axis, str):
        s = axis.strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        name = s.lstrip("+-")
        if name not in _AXIS_NAMES:
            raise ValueError(
                f"axis {axis!r}: expected 'x', 'y', 'z' (optionally signed) or a 3-vector"
            )
        out = np.zeros(3)
        out[_AXIS_NAMES[name]] = sign
        return out
    a = np.asarray(axis, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"axis {axis!r}: expected a finite 3-vector")
    n = np.linalg.norm(a)
    if n < 1e-12:
        raise ValueError(f"axis {axis!r}: must not be the zero vector")
    return a / n


def _check_duration(T: float, what: str) -> float:
    T = float(T)
    if not np.isfinite(T) or T <= 0.0:
        raise ValueError(f"{what}: duration must be a positive number of seconds, got {T!r}")
    return T


def _tau(tau: np.ndarray) -> np.ndarray:
    return np.atleast_1d(np.asarray(tau, dtype=float))


class Segment:
    """Base of all segments: ``duration`` and ``evaluate(tau) -> (R (N,3,3), w (N,3))``."""

    duration: float

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def end_rotation(self) -> np.ndarray:
        """R(T), the relative rotation at the end of the segment."""
        return self.evaluate(np.array([self.duration]))[0][0]

    def kinks(self) -> tuple[float, ...]:
        """Interior local times where the motion is only piecewise smooth (for quadrature)."""
        return ()


@dataclass(frozen=True)
class Rest(Segment):
    """Held still: R = I, w = 0."""

    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration(self.duration, "Rest"))

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = _tau(tau).shape[0]
        return np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.zeros((n, 3))

    def end_rotation(self) -> np.ndarray:
        return np.eye(3)


@dataclass(frozen=True)
class Rotate(Segment):
    """Rotation by ``angle`` [rad] about a fixed body ``axis`` in ``duration`` seconds.

    Profile angle * (s - sin(2 pi s)/(2 pi)), s = tau/T: rate angle/T * (1 - cos 2 pi s) and
    angular acceleration vanish at both ends, so segments join smoothly.  Peak rate 2*angle/T.
    """

    axis: np.ndarray | str | Sequence[float]
    angle: float
    duration: float
    unit_axis: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration(self.duration, "Rotate"))
        if not np.isfinite(self.angle):
            raise ValueError(f"Rotate: angle must be finite, got {self.angle!r}")
        object.__setattr__(self, "unit_axis", parse_axis(self.axis))

    @property
    def peak_rate(self) -> float:
        return 2.0 * abs(self.angle) / self.duration

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = _tau(tau) / self.duration
        th = self.angle * (s - np.sin(TWO_PI * s) / TWO_PI)
        thd = self.angle / self.duration * (1.0 - np.cos(TWO_PI * s))
        a = self.unit_axis
        # For a fixed axis R = exp(th [a x]) and R^T dR/dtau = thd [a x]: w = thd * a exactly.
        return exp_so3(th[:, None] * a), thd[:, None] * a

    def end_rotation(self) -> np.ndarray:
        return exp_so3(self.angle * self.unit_axis)


def Turns(axis: np.ndarray | str | Sequence[float], n_turns: float, duration: float) -> Rotate:
    """Whole turns about a body axis (back to the same attitude when n_turns is an integer)."""
    return Rotate(axis, TWO_PI * float(n_turns), duration)


# Paper Eq 30: amplitudes [rad] and periods [s] of heading psi, pitch theta, roll phi.
SEA_AMPLITUDE = np.radians([5.0, 7.0, 10.0])
SEA_PERIOD = np.array([7.0, 5.0, 6.0])


def _ramp(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """0 -> 1 on x in [0, 1] with zero 1st and 2nd derivative at both ends; value, d/dx, d2/dx2."""
    x = np.clip(x, 0.0, 1.0)
    return (
        x - np.sin(TWO_PI * x) / TWO_PI,
        1.0 - np.cos(TWO_PI * x),
        TWO_PI * np.sin(TWO_PI * x),
    )


def euler_zyx(psi: np.ndarray, theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Vectorized ``Rz(psi) @ Ry(theta) @ Rx(phi)``, shape (N, 3, 3)."""
    cps, sps = np.cos(psi), np.sin(psi)
    cth, sth = np.cos(theta), np.sin(theta)
    cph, sph = np.cos(phi), np.sin(phi)
    R = np.empty(np.shape(psi) + (3, 3))
    R[..., 0, 0] = cps * cth
    R[..., 0, 1] = cps * sth * sph - sps * cph
    R[..., 0, 2] = cps * sth * cph + sps * sph
    R[..., 1, 0] = sps * cth
    R[..., 1, 1] = sps * sth * sph + cps * cph
    R[..., 1, 2] = sps * sth * cph - cps * sph
    R[..., 2, 0] = -sth
    R[..., 2, 1] = cth * sph
    R[..., 2, 2] = cth * cph
    return R


@dataclass(frozen=True)
class Sea(Segment):
    """Paper Eq 30 sea motion times ``scale``: R = Rz(psi) Ry(theta) Rx(phi) with
    psi = 5 deg cos(2 pi t/7), theta = 7 deg cos(2 pi t/5), phi = 10 deg cos(2 pi t/6).

    ``windowed=True`` multiplies the angles by a taper that rises over ``ramp_s`` seconds
    (zero value, rate and acceleration at both ends) so the segment starts and ends at R = I.
    ``windowed=False`` is Eq 30 exactly: R(0) is the Eq 30 attitude, not I.
    """

    duration: float
    scale: float = 1.0
    windowed: bool = True
    ramp_s: float = 6.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration(self.duration, "Sea"))
        if not np.isfinite(self.scale):
            raise ValueError(f"Sea: scale must be finite, got {self.scale!r}")
        if self.windowed and not self.ramp_s > 0.0:
            raise ValueError(f"Sea: ramp_s must be positive, got {self.ramp_s!r}")

    def kinks(self) -> tuple[float, ...]:
        r = min(self.ramp_s, 0.5 * self.duration)
        if not self.windowed:
            return ()
        return (r,) if 2 * r >= self.duration else (r, self.duration - r)

    def angles(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Euler angles [psi, theta, phi] (N, 3) and their time derivatives (N, 3)."""
        t = _tau(tau)[:, None]
        wv = TWO_PI / SEA_PERIOD
        amp = self.scale * SEA_AMPLITUDE
        ang = amp * np.cos(wv * t)
        angd = -amp * wv * np.sin(wv * t)
        if not self.windowed:
            return ang, angd
        r = min(self.ramp_s, 0.5 * self.duration)
        up, upd, _ = _ramp(t / r)
        dn, dnd, _ = _ramp((self.duration - t) / r)
        W = up * dn  # one of the two factors is 1 except on very short segments
        Wd = upd / r * dn - up * dnd / r
        return W * ang, Wd * ang + W * angd

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ang, angd = self.angles(tau)
        psi, th, ph = ang.T
        psid, thd, phd = angd.T
        R = euler_zyx(psi, th, ph)
        # Body rate of a ZYX Euler sequence (standard kinematics, exact).
        sph, cph = np.sin(ph), np.cos(ph)
        sth, cth = np.sin(th), np.cos(th)
        w = np.stack(
            [
                phd - psid * sth,
                thd * cph + psid * cth * sph,
                -thd * sph + psid * cth * cph,
            ],
            axis=-1,
        )
        return R, w


class Trajectory:
    """Segments concatenated from ``C_start``; each starts at the previous one's end attitude.

    ``attitude(t)`` (N,3,3) and ``omega_nb_b(t)`` (N,3) are vectorized over t >= 0.  After
    ``duration`` the IMU holds its end attitude with zero rate (what a device does once the
    motion has ended).  An empty segment list is a rest of any length at ``C_start``.
    """

    def __init__(self, C_start: np.ndarray, segments: Sequence[Segment]) -> None:
        C = np.array(C_start, dtype=float)
        if C.shape != (3, 3) or not np.allclose(C @ C.T, np.eye(3), atol=1e-9):
            raise ValueError("Trajectory: C_start must be a 3x3 rotation matrix")
        self.C_start = C
        self.segments: tuple[Segment, ...] = tuple(segments)
        for s in self.segments:
            if not isinstance(s, Segment):
                raise ValueError(f"Trajectory: {s!r} is not a motion segment")
        self.bounds = np.concatenate([[0.0], np.cumsum([s.duration for s in self.segments])])
        starts = [C]
        for s in self.segments:
            starts.append(starts[-1] @ s.end_rotation())
        self._C0 = starts[:-1]
        self.C_end = starts[-1]

    @property
    def duration(self) -> float:
        return float(self.bounds[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        """Times where the motion is only piecewise smooth (joins, ramp ends, the end)."""
        pts = list(self.bounds[1:])
        for t0, seg in zip(self.bounds[:-1], self.segments, strict=True):
            pts.extend(t0 + k for k in seg.kinks())
        return np.unique(np.array(pts, dtype=float))

    def state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(C_nb (N,3,3), omega_nb_b (N,3)) at times t (s from the trajectory start)."""
        t = _tau(t)
        if t.size and (not np.all(np.isfinite(t)) or t.min() < -1e-12):
            raise ValueError("Trajectory: times must be finite and >= 0")
        n = t.shape[0]
        C = np.empty((n, 3, 3))
        w = np.zeros((n, 3))
        C[:] = self.C_end
        if not self.segments:
            return C, w
        m = len(self.segments)
        k = np.clip(np.searchsorted(self.bounds, t, side="right") - 1, 0, m)
        # t == duration (to rounding) belongs to the last segment, whose end rate may be
        # nonzero (un-windowed sea); index m means strictly after the end: hold still.
        k[(k == m) & (t <= self.duration * (1.0 + 1e-14) + 1e-14)] = m - 1
        for i, seg in enumerate(self.segments):
            sel = np.nonzero(k == i)[0]
            if sel.size == 0:
                continue
            tau = np.clip(t[sel] - self.bounds[i], 0.0, seg.duration)
            R, wi = seg.evaluate(tau)
            C[sel] = self._C0[i] @ R
            w[sel] = wi
        return C, w

    def attitude(self, t: np.ndarray) -> np.ndarray:
        return self.state(t)[0]

    def omega_nb_b(self, t: np.ndarray) -> np.ndarray:
        return self.state(t)[1]

    def max_rate(self, n: int = 4001) -> float:
        """Largest |omega_nb_b| on a fine grid (for plan checks and reports)."""
        if not self.segments:
            return 0.0
        t = np.linspace(0.0, self.duration, n)
        return float(np.linalg.norm(self.omega_nb_b(t), axis=1).max())


def net_rotation(segments: Sequence[Segment]) -> np.ndarray:
    """Product of the segments' end rotations: I when a motion returns to where it started."""
    R = np.eye(3)
    for s in segments:
        R = R @ s.end_rotation()
    return R
