"""Simulated plate-to-plate datasets and campaigns: exact truth, inverted calibration, noise.

Truth (stationary site, rotation about the measurement point, no transport rate):
    omega_ib_b = omega_nb_b + C_nb^T omega_ie_n,      f_b = C_nb^T (-g_n)   (f^n = [0, 0, -g]).
Increments are the exact integrals of these over each sample interval (Gauss-Legendre on
every interval, split where the motion is only piecewise smooth).

Raw outputs: white noise is added to the *true* samples, then the truth calibration is
inverted (``Calibration.invert``'s formulas, row-independent), so ``truth.apply(raw)`` gives
true + noise to rounding and the noise model holds exactly in the navigation frame.
Increments integrate the raw sensor's *instantaneous* output (the model inverted at every
quadrature node), as an integrating sensor does; their noise goes through the model's
linear part.  Optional
Gauss-Markov bias instability is added the same way; optional quantization acts on the raw
increments with the residual carried, so it never accumulates.  The streaming model behind
the simulated serial/CAN devices (``drivers.sim.imu.SimulatedImu``) uses the same truth and
chain.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from solver.campaign import SAMPLE_KINDS, TABLE1_NOISE, Campaign, Dataset, NoiseModel
from solver.earth import Site
from solver.io.plan import builtin_plan, get_plan
from solver.model import Calibration
from solver.motion import Rest, Rotate, Segment, Trajectory
from solver.plans import REST_S, Plan, plan_plates
from solver.plates import Plate
from solver.rotation import exp_so3
from solver.thermal import ThermalOptions
from solver.units import ARCSEC, DEG_PER_H, MM, PPM, UG

DEFAULT_SITE = Site(latitude_deg=35.7, longitude_deg=51.4, height_m=1200.0)
GL_NODES = 4  # per sample interval: relative quadrature error < 1e-15 up to ~3 rad/s at 100 Hz
RATE_RANGE_HZ = (1.0, 10000.0)


# --- truth ----------------------------------------------------------------------------------
def true_imu(traj: Trajectory, site: Site, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact (omega_ib_b (N,3), f_b (N,3)) at times t (s from the trajectory start)."""
    C, w = traj.state(t)
    return w + _to_body(C, site.omega_ie_n), _to_body(C, -site.g_n)


def _to_body(C: np.ndarray, v: np.ndarray) -> np.ndarray:
    """C^T v, elementwise: a chunked stream must compute each row exactly as an unchunked one,
    and BLAS kernels differ by array size in the last bit, hence no matmul/einsum here."""
    return C[:, 0, :] * v[0] + C[:, 1, :] * v[1] + C[:, 2, :] * v[2]


def _rows_times(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """x @ M for x (N,3), elementwise so each row is independent of N."""
    return x[:, 0:1] * M[0] + x[:, 1:2] * M[1] + x[:, 2:3] * M[2]


def invert_rows(cal: Calibration, gyro: np.ndarray, accel: np.ndarray, kind: str, dt: float):
    """``Calibration.invert`` (same formulas, same fixed-point count) with row-independent
    arithmetic, so a chunked stream reproduces the unchunked one bit for bit."""
    scale = dt if kind == "increment" else 1.0
    w_t, f_t = gyro / scale, accel / scale
    Mi = np.linalg.inv(cal.gyro_matrix).T
    b, e = cal.gyro_bias, cal.gyro_quadratic
    w_r = _rows_times(w_t - b, Mi)
    for _ in range(4):
        w_r = _rows_times(w_t - b - e * w_r**2, Mi)
    Ai = np.linalg.inv(cal.accel_matrix).T
    s = w_t * w_t
    cent = (s[:, 0:1] + s[:, 1:2] + s[:, 2:3]) - s
    f_r = _rows_times(f_t - cal.accel_bias - cal.lever_arm * cent, Ai)
    return w_r * scale, f_r * scale


def invert_rows_varying(V: np.ndarray, gyro: np.ndarray, accel: np.ndarray, kind: str,
                        dt: float):
    """``invert_rows`` with a calibration vector per row, ``V`` (N, 30) (a calibration that
    moves with temperature): the same formulas, per-row matrices."""
    scale = dt if kind == "increment" else 1.0
    w_t, f_t = gyro / scale, accel / scale
    gi = [5 * i + j for i in range(3) for j in range(3)]
    Mg = V[:, gi].reshape(-1, 3, 3)
    Ma = V[:, [15 + k for k in gi]].reshape(-1, 3, 3)
    b, e = V[:, [3, 8, 13]], V[:, [4, 9, 14]]
    Mgi, Mai = np.linalg.inv(Mg), np.linalg.inv(Ma)
    w_r = np.einsum("nij,nj->ni", Mgi, w_t - b)
    for _ in range(4):
        w_r = np.einsum("nij,nj->ni", Mgi, w_t - b - e * w_r**2)
    s = w_t * w_t
    cent = (s[:, 0:1] + s[:, 1:2] + s[:, 2:3]) - s
    f_r = np.einsum("nij,nj->ni", Mai, f_t - V[:, [18, 23, 28]] - V[:, [19, 24, 29]] * cent)
    return w_r * scale, f_r * scale


@dataclass(frozen=True)
class ThermalTruth:
    """Temperature dependence of the true calibration (SI per degC^p, rows p = 1, 2, ...):
    k(T) = k + sum_p coefficients[p-1] (T - reference_c)^p, k the campaign's truth."""

    coefficients: np.ndarray  # (order, 30)
    reference_c: float = 25.0

    def __post_init__(self) -> None:
        c = np.atleast_2d(np.asarray(self.coefficients, dtype=float))
        if c.ndim != 2 or c.shape[1] != 30 or not np.all(np.isfinite(c)):
            raise ValueError("ThermalTruth.coefficients: expected finite (order, 30)")
        object.__setattr__(self, "coefficients", c)

    def vectors(self, base: Calibration, temp_c: np.ndarray) -> np.ndarray:
        """(N, 30) calibration vectors at temperatures ``temp_c`` (N,)."""
        dT = np.asarray(temp_c, dtype=float)[:, None] - self.reference_c
        V = np.repeat(base.vector[None, :], dT.shape[0], axis=0)
        for p, row in enumerate(self.coefficients, start=1):
            V = V + row[None, :] * dT**p
        return V

    def at(self, base: Calibration, temp_c: float) -> Calibration:
        return Calibration(self.vectors(base, np.array([temp_c]))[0])


# Typical temperature coefficients of FOG / Q-Flex units, SI per degC, by parameter group.
TYPICAL_THERMAL = {"gyro_scale": 2 * PPM, "gyro_misalignment": 0.5 * ARCSEC,
                   "gyro_bias": 0.005 * DEG_PER_H, "gyro_quadratic": 0.5 * PPM,
                   "accel_scale": 10 * PPM, "accel_misalignment": 0.5 * ARCSEC,
                   "accel_bias": 20 * UG, "accel_lever_arm": 0.1 * MM}


def typical_thermal_truth(rng: np.random.Generator, order: int = 1,
                          reference_c: float = 25.0) -> ThermalTruth:
    """Random signs, 0.5-1.5x the typical size per degC (k2: a tenth of it per degC^2)."""
    from solver.model import PARAM_GROUPS

    mag = np.array([TYPICAL_THERMAL[g] for g in PARAM_GROUPS])
    return ThermalTruth(np.array([rng.choice([-1.0, 1.0], 30) * mag * rng.uniform(0.5, 1.5, 30)
                                  / 10.0**p for p in range(order)]), reference_c)


def true_increments(
    traj: Trajectory, site: Site, rate_hz: float, n: int, first: int = 0, nodes: int = GL_NODES,
    raw: Calibration | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact (dtheta (n,3), dv (n,3)) over ((first+j) h, (first+j+1) h], j = 0..n-1.

    ``raw``: integrate instead the raw instantaneous outputs of a sensor with that
    calibration (its model inverted at every quadrature node; an (n, 30) array: one
    calibration vector per interval, as ``invert_rows_varying``): an integrating sensor
    integrates its instantaneous output, so the gyro quadratic and the accelerometer size
    effect act on the instantaneous rate, not on the interval's mean rate.

    Interval edges are computed from integer indices, so a stream cut into chunks gets the
    same numbers bit for bit.
    """
    h = 1.0 / rate_hz
    x, wts = np.polynomial.legendre.leggauss(nodes)
    j = np.arange(first, first + n, dtype=float)
    a = j * h
    b = (j + 1.0) * h
    # Midpoints and the exact half-width h/2 (not (b - a)/2, which carries the rounding of
    # t ~ 56 s into the width: 1e-13 relative at 100 Hz).
    out = _gl(traj, site, (j + 0.5) * h, np.full(n, 0.5 * h), x, wts, raw)
    # Intervals holding breakpoints (integrand only C^1 or C^2 there): integrate piecewise.
    cuts: dict[int, list[float]] = {}
    for bp in traj.breakpoints:
        k = int(np.floor(bp * rate_hz)) - first
        for kk in (k - 1, k, k + 1):
            if 0 <= kk < n and a[kk] < bp < b[kk] and min(bp - a[kk], b[kk] - bp) > 1e-12 * h:
                cuts.setdefault(kk, []).append(float(bp))
    for kk, pts in cuts.items():
        edges = np.array([a[kk], *sorted(pts), b[kk]])
        mids, halves = 0.5 * (edges[:-1] + edges[1:]), 0.5 * np.diff(edges)
        raw_k = raw[kk:kk + 1].repeat(mids.size, axis=0) if isinstance(raw, np.ndarray) else raw
        out[kk] = _gl(traj, site, mids, halves, x, wts, raw_k).sum(axis=0)
    return out[:, :3].copy(), out[:, 3:].copy()


def _gl(traj: Trajectory, site: Site, mid: np.ndarray, half: np.ndarray, x, wts,
        raw: Calibration | np.ndarray | None = None) -> np.ndarray:
    """Gauss-Legendre integral of [omega_ib_b, f_b] (or the raw outputs of a sensor with
    calibration ``raw``) over each [mid - half, mid + half]."""
    t = (mid[:, None] + half[:, None] * x[None, :]).ravel()
    om, f = true_imu(traj, site, t)
    if isinstance(raw, np.ndarray):
        om, f = invert_rows_varying(np.repeat(raw, x.shape[0], axis=0), om, f, "rate", 1.0)
    elif raw is not None:
        om, f = invert_rows(raw, om, f, "rate", 1.0)
    vals = np.concatenate([om, f], axis=1).reshape(mid.shape[0], x.shape[0], 6)
    acc = wts[0] * vals[:, 0]
    for k in range(1, x.shape[0]):
        acc = acc + wts[k] * vals[:, k]
    return half[:, None] * acc


def true_samples(
    traj: Trajectory, site: Site, kind: str, rate_hz: float, n: int, first: int = 0,
    raw: Calibration | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """True samples of either kind (timing as in :mod:`solver.campaign`); ``raw`` as in
    :func:`true_increments` (increment kind only)."""
    if kind == "rate":
        t = np.arange(first, first + n, dtype=float) / rate_hz
        return true_imu(traj, site, t)
    return true_increments(traj, site, rate_hz, n, first, raw=raw)


# --- sensor error options -------------------------------------------------------------------
@dataclass(frozen=True)
class BiasInstability:
    """First-order Gauss-Markov bias (stationary sigma, correlation time), per axis."""

    gyro_sigma: float  # rad/s
    accel_sigma: float  # m/s^2
    tau_s: float

    def __post_init__(self) -> None:
        if not (self.gyro_sigma >= 0 and self.accel_sigma >= 0 and self.tau_s > 0):
            raise ValueError("BiasInstability: sigmas must be >= 0 and tau_s > 0")


@dataclass(frozen=True)
class BiasRandomWalk:
    """Random walk of the bias, per axis (a number or [x, y, z]): gyro rate random walk
    [rad/s/sqrt(s)], accel random walk [m/s^2/sqrt(s)].  The walk starts at zero with the
    stream: in a simulated campaign every dataset starts at the calibration's bias and
    wanders from there (what :mod:`solver.bias_noise` models); the streaming device walks on
    over its whole life."""

    gyro_k: float | tuple[float, float, float]
    accel_k: float | tuple[float, float, float]

    def __post_init__(self) -> None:
        for name in ("gyro_k", "accel_k"):
            v = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,))
            if not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueError(f"BiasRandomWalk.{name}: expected values >= 0, got {v}")
            object.__setattr__(self, name, tuple(float(x) for x in v))


@dataclass(frozen=True)
class Quantization:
    """Quantum of the raw increment outputs (increment kind only)."""

    gyro_rad: float
    accel_m_s: float

    def __post_init__(self) -> None:
        if not (self.gyro_rad > 0 and self.accel_m_s > 0):
            raise ValueError("Quantization: quanta must be positive (rad, m/s)")


class SensorErrors:
    """Stateful noise/bias/quantization chain; draws in sample order so any chunking of the
    same stream gives identical output."""

    def __init__(
        self,
        truth: Calibration,
        kind: str,
        rate_hz: float,
        noise: NoiseModel | None,
        rng: np.random.Generator,
        bias_instability: BiasInstability | None = None,
        quantization: Quantization | None = None,
        bias_random_walk: BiasRandomWalk | None = None,
    ) -> None:
        check_kind_rate(kind, rate_hz)
        if quantization is not None and kind != "increment":
            raise ValueError("quantization applies to the 'increment' sample kind only")
        self.truth, self.kind, self.rate_hz = truth, kind, float(rate_hz)
        self.h = 1.0 / self.rate_hz
        self.noise, self.bias_instability, self.quantization = noise, bias_instability, quantization
        # Separate streams: adding an option never changes the white noise of a seed.
        self._rng_white, self._rng_gm, self._rng_rw = rng.spawn(3)
        self.bias_random_walk = bias_random_walk
        self._rw_state: np.ndarray | None = None
        per = np.sqrt(self.h) if kind == "increment" else np.sqrt(self.rate_hz)
        self._sigma = (
            np.zeros(6) if noise is None else np.repeat([noise.arw * per, noise.vrw * per], 3)
        )
        self._gm_state: np.ndarray | None = None
        self._q_residual = np.zeros(6)

    def sample(self, traj: Trajectory, site: Site, n: int, first: int = 0,
               truth_rows: np.ndarray | None = None):
        """The next ``n`` raw samples along ``traj`` (sample indices from ``first``).  Rate
        kind: the truth inverted per sample.  Increment kind: the integrals of the raw
        instantaneous outputs (:func:`true_increments` with ``raw``), then the noise
        through the linear part of the inverted model (the quadratic term's share of the
        noise is ~1e-6 of it).  ``truth_rows`` as in :meth:`apply`."""
        if self.kind == "rate":
            g, a = true_samples(traj, site, "rate", self.rate_hz, n, first)
            return self.apply(g, a, truth_rows)
        raw = self.truth if truth_rows is None else truth_rows
        g, a = true_increments(traj, site, self.rate_hz, n, first, raw=raw)
        return self.apply(g, a, truth_rows, integrated=True)

    def apply(self, gyro_true: np.ndarray, accel_true: np.ndarray,
              truth_rows: np.ndarray | None = None, integrated: bool = False):
        """Raw samples; ``truth_rows`` (n, 30) replaces the truth calibration row by row (a
        temperature-dependent calibration).  ``integrated``: the inputs are already the raw
        sensor's increments without noise (see :meth:`sample`)."""
        n = gyro_true.shape[0]
        if n == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        x = np.concatenate([gyro_true, accel_true], axis=1)
        dx = np.zeros_like(x) if integrated else x
        if self.noise is not None:
            dx = dx + self._rng_white.standard_normal((n, 6)) * self._sigma
        if self.bias_instability is not None:
            dx = dx + self._gauss_markov(n) * (self.h if self.kind == "increment" else 1.0)
        if self.bias_random_walk is not None:
            dx = dx + self._random_walk(n) * (self.h if self.kind == "increment" else 1.0)
        if integrated:
            # The noise through the model's linear part (the nominal truth's matrices: a
            # temperature-dependent part changes them by ppm, negligible for the noise).
            Mi = np.linalg.inv(self.truth.gyro_matrix).T
            Ai = np.linalg.inv(self.truth.accel_matrix).T
            g = x[:, :3] + _rows_times(dx[:, :3], Mi)
            a = x[:, 3:] + _rows_times(dx[:, 3:], Ai)
        elif truth_rows is None:
            g, a = invert_rows(self.truth, dx[:, :3], dx[:, 3:], self.kind, self.h)
        else:
            g, a = invert_rows_varying(truth_rows, dx[:, :3], dx[:, 3:], self.kind, self.h)
        if self.quantization is not None:
            g, a = self._quantize(np.concatenate([g, a], axis=1))
        return g, a

    def _gauss_markov(self, n: int) -> np.ndarray:
        bi = self.bias_instability
        assert bi is not None
        sig = np.repeat([bi.gyro_sigma, bi.accel_sigma], 3)
        phi = np.exp(-self.h / bi.tau_s)
        if self._gm_state is None:  # start in the stationary distribution
            self._gm_state = self._rng_gm.standard_normal(6) * sig
        drive = self._rng_gm.standard_normal((n, 6)) * (np.sqrt(1.0 - phi * phi) * sig)
        # b_k = phi b_{k-1} + drive_k, with b_{-1} the carried state.
        out, _ = lfilter([1.0], [1.0, -phi], drive, axis=0, zi=(phi * self._gm_state)[None, :])
        self._gm_state = out[-1].copy()
        return out

    def _random_walk(self, n: int) -> np.ndarray:
        rw = self.bias_random_walk
        assert rw is not None
        step = np.sqrt(self.h) * np.array([*rw.gyro_k, *rw.accel_k])
        drive = self._rng_rw.standard_normal((n, 6)) * step
        if self._rw_state is None:  # the walk is zero at the first sample
            drive[0] = 0.0
            self._rw_state = np.zeros(6)
        # Running sum seeded with the carried state: the same additions in the same order
        # however the stream is cut.
        out = np.cumsum(np.vstack([self._rw_state[None, :], drive]), axis=0)[1:]
        self._rw_state = out[-1].copy()
        return out

    def _quantize(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = self.quantization
        assert q is not None
        quantum = np.repeat([q.gyro_rad, q.accel_m_s], 3)
        c = self._q_residual + np.cumsum(raw, axis=0)
        counts = np.round(c / quantum)
        out = np.diff(np.vstack([np.zeros((1, 6)), counts]), axis=0) * quantum
        self._q_residual = c[-1] - counts[-1] * quantum  # carried, |residual| <= quantum/2
        return out[:, :3], out[:, 3:]


def check_kind_rate(kind: str, rate_hz: float) -> None:
    if kind not in SAMPLE_KINDS:
        raise ValueError(f"sample kind {kind!r}: allowed {list(SAMPLE_KINDS)}")
    lo, hi = RATE_RANGE_HZ
    if not (np.isfinite(rate_hz) and lo <= rate_hz <= hi):
        raise ValueError(f"sample rate {rate_hz!r} Hz: allowed {lo:g} to {hi:g} Hz")


# --- datasets -------------------------------------------------------------------------------
@dataclass(frozen=True)
class DatasetInfo:
    """Truth behind one simulated dataset."""

    name: str
    plate: str
    plate_error: np.ndarray  # rad, the IMU sits at exp([eps x]) C_plate at start and end
    C_start: np.ndarray  # true C_nb at t = 0
    C_end: np.ndarray  # true C_nb at the end (== C_start for a closed motion)
    trajectory: Trajectory
    motion: str = ""


def n_samples(duration: float, kind: str, rate_hz: float) -> int:
    """Rows covering ``duration``: rate kind t = 0..(N-1)h, increment kind (0, N h]."""
    m = int(np.ceil(duration * rate_hz - 1e-6))
    return m + 1 if kind == "rate" else m


def simulate_dataset(
    name: str,
    plate: Plate,
    motion: Sequence[Segment],
    site: Site,
    truth: Calibration,
    kind: str,
    rate_hz: float,
    noise: NoiseModel | None,
    rng: np.random.Generator,
    rest_s: float = REST_S,
    bias_instability: BiasInstability | None = None,
    quantization: Quantization | None = None,
    motion_name: str = "",
    end_lock_error: tuple[str, float] | None = None,
    true_plate: Plate | None = None,
    rest_end_s: float | None = None,
    bias_random_walk: BiasRandomWalk | None = None,
    temperature: tuple[float, float] | None = None,
    thermal_truth: ThermalTruth | None = None,
) -> tuple[Dataset, DatasetInfo]:
    """One dataset: rest ``rest_s``, ``motion``, rest ``rest_end_s`` (default ``rest_s``),
    starting on ``plate`` with a plate repeatability error eps ~ N(0, plate_sigma^2 I) shared by
    start and end.

    ``temperature`` (start deg C, ramp deg C/h) gives the IMU's temperature per sample (the
    dataset's ``temp_c``); with ``thermal_truth`` the true calibration follows it sample by
    sample.

    Departures: ``end_lock_error`` (axis, arcsec) re-locks the IMU that far off its start
    pose (a 0.25 s rotation before the final rest: the gyro sees it, the plate does not);
    ``true_plate`` is where the pose really is (a survey error of the declared ``plate``)."""
    check_kind_rate(kind, rate_hz)
    rng_plate, rng_sensor = rng.spawn(2)
    sigma_p = 0.0 if noise is None else noise.plate_sigma
    eps = rng_plate.standard_normal(3) * sigma_p
    C0 = exp_so3(eps) @ (plate if true_plate is None else true_plate).C_nb
    lock = () if end_lock_error is None else (
        Rotate(end_lock_error[0], end_lock_error[1] * ARCSEC, 0.25),)
    traj = Trajectory(C0, (Rest(rest_s), *motion, *lock,
                           Rest(rest_s if rest_end_s is None else rest_end_s)))
    n = n_samples(traj.duration, kind, rate_hz)
    errs = SensorErrors(truth, kind, rate_hz, noise, rng_sensor, bias_instability, quantization,
                        bias_random_walk)
    temp = None
    if temperature is not None:
        t = (np.arange(n) + (1.0 if kind == "increment" else 0.0)) / rate_hz
        temp = temperature[0] + temperature[1] * t / 3600.0
    elif thermal_truth is not None:
        raise ValueError("thermal_truth needs a temperature (start deg C, ramp deg C/h)")
    rows = None if thermal_truth is None else thermal_truth.vectors(truth, temp)
    g_raw, a_raw = errs.sample(traj, site, n, truth_rows=rows)
    ds = Dataset(name=name, plate=plate.name, kind=kind, rate_hz=float(rate_hz),
                 gyro=g_raw, accel=a_raw, temperature=temp)
    info = DatasetInfo(name, plate.name, eps, C0, traj.C_end, traj, motion_name)
    return ds, info


# --- truth calibration ----------------------------------------------------------------------
def default_truth(rng: np.random.Generator) -> Calibration:
    """Nominal plus injected errors of random sign: scale 100-400 ppm, misalignment 20-40",
    gyro bias 0.05 deg/h, gyro quadratic 1e-6 s/rad, accel bias 500 ug, lever arm 3 cm."""

    def sign(k: int) -> np.ndarray:
        return rng.choice([-1.0, 1.0], size=k)

    def mis() -> np.ndarray:
        M = np.zeros((3, 3))
        off = ~np.eye(3, dtype=bool)
        M[off] = sign(6) * rng.uniform(20.0, 40.0, 6) * ARCSEC
        return M

    Mg = np.eye(3) + np.diag(sign(3) * rng.uniform(100.0, 400.0, 3) * PPM) + mis()
    Ma = np.eye(3) + np.diag(sign(3) * rng.uniform(100.0, 400.0, 3) * PPM) + mis()
    return Calibration.from_parts(
        Mg,
        sign(3) * 0.05 * DEG_PER_H,
        sign(3) * 1e-6,
        Ma,
        sign(3) * 500.0 * UG,
        sign(3) * 30.0 * MM,
    )


# --- campaigns ------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimulatedCampaign:
    campaign: Campaign
    truth: Calibration
    infos: tuple[DatasetInfo, ...]
    plan: str


def simulate_campaign(
    plan: str | Plan = "standard",
    seed: int = 0,
    rate_hz: float = 100.0,
    kind: str = "rate",
    noise: NoiseModel | None = TABLE1_NOISE,
    truth: Calibration | None = None,
    initial: Calibration | None = None,
    site: Site | None = None,
    imu_serial: str = "SIM-0001",
    imu_model: str = "benchd-sim FOG/Q-Flex",
    rest_s: float | None = None,
    bias_instability: BiasInstability | None = None,
    quantization: Quantization | None = None,
    declared_noise: NoiseModel | None = None,
    end_lock_errors: Mapping[int, tuple[str, float]] | None = None,
    true_site: Site | None = None,
    plate_offsets_arcsec: Mapping[str, Sequence[float]] | None = None,
    plate_sigma_arcsec: Mapping[str, Sequence[float]] | None = None,
    max_datasets: int | None = None,
    bias_random_walk: BiasRandomWalk | None = None,
    temperature_c: float | Sequence[float] | None = None,
    temperature_ramp_c_per_h: float = 0.0,
    thermal_truth: ThermalTruth | None = None,
    thermal: ThermalOptions | None = None,
) -> SimulatedCampaign:
    """A whole simulated campaign of ``plan`` (a :class:`Plan` or a built-in plan's name),
    deterministic for ``seed``.  Each dataset rests as its plan says unless ``rest_s`` is
    given (then both rests of every dataset).

    ``noise=None`` gives noise-free data (and no plate error).  The campaign's declared noise
    model (what the estimator weights with) is ``declared_noise``, else ``noise``, else Table 1
    so that default weights stay finite on noise-free data.

    Departures from the ideal bench, for tests: ``end_lock_errors`` {dataset index: (axis,
    arcsec)} bad re-locks; ``true_site`` the physics (e.g. gravity 30 mGal off) while the
    campaign declares ``site``; ``plate_offsets_arcsec`` {plate: [roll, pitch, yaw]} survey
    errors common to a pose's datasets (``plate_sigma_arcsec`` declares their 1 sigma in
    campaign.json); ``max_datasets`` keeps only the plan's first datasets; ``declared_noise``
    a wrong noise model.

    Temperature: ``temperature_c`` one start value (then ``temperature_ramp_c_per_h`` runs
    through the campaign, datasets back to back) or one per dataset (soaks; the ramp then
    runs within each dataset); ``thermal_truth`` makes the truth follow it sample by sample
    (``truth`` stays the calibration at ``thermal_truth.reference_c``); ``thermal`` is the
    campaign's request for coefficients (campaign.json ``thermal``).
    """
    check_kind_rate(kind, rate_hz)
    plan_obj = plan if isinstance(plan, Plan) else builtin_plan(plan)
    datasets_plan = get_plan(plan_obj)
    if max_datasets is not None:
        datasets_plan = datasets_plan[:max_datasets]
    site = DEFAULT_SITE if site is None else site
    physics = site if true_site is None else true_site
    offsets = dict(plate_offsets_arcsec or {})
    locks = dict(end_lock_errors or {})
    ss = np.random.SeedSequence(int(seed))
    ss_truth, *ss_ds = ss.spawn(1 + len(datasets_plan))
    if truth is None:
        truth = default_truth(np.random.default_rng(ss_truth))
    datasets, infos = [], []
    elapsed = 0.0  # device time at each dataset's start (datasets back to back)
    if temperature_c is not None and not np.isscalar(temperature_c) and \
            len(temperature_c) != len(datasets_plan):  # type: ignore[arg-type]
        raise ValueError(f"temperature_c: one start temperature per dataset "
                         f"({len(datasets_plan)}), got {len(temperature_c)}")  # type: ignore
    for i, (dp, s) in enumerate(zip(datasets_plan, ss_ds, strict=True)):
        temp = None
        if temperature_c is not None:
            start = (float(temperature_c) + temperature_ramp_c_per_h * elapsed / 3600.0
                     if np.isscalar(temperature_c) else float(temperature_c[i]))  # type: ignore
            temp = (start, float(temperature_ramp_c_per_h))
        p = dp.plate
        off = offsets.get(p.name)
        true_plate = None if off is None else Plate(
            p.name, p.roll_deg + off[0] / 3600.0, p.pitch_deg + off[1] / 3600.0,
            p.yaw_deg + off[2] / 3600.0)
        ds, info = simulate_dataset(
            f"ds{i + 1:02d}.csv", p, dp.motion, physics, truth, kind, rate_hz, noise,
            np.random.default_rng(s), dp.rest_start_s if rest_s is None else rest_s,
            bias_instability, quantization, dp.name, locks.get(i), true_plate,
            rest_end_s=dp.rest_end_s if rest_s is None else rest_s,
            bias_random_walk=bias_random_walk, temperature=temp, thermal_truth=thermal_truth,
        )
        elapsed += ds.duration
        datasets.append(ds)
        infos.append(info)
    if declared_noise is None:
        declared_noise = noise if noise is not None else TABLE1_NOISE
    plates = {**plan_plates(datasets_plan), **plan_obj.plates}
    for name, sig in (plate_sigma_arcsec or {}).items():
        q = plates[name]
        plates[name] = Plate(q.name, q.roll_deg, q.pitch_deg, q.yaw_deg,
                             (float(sig[0]), float(sig[1]), float(sig[2])))
    camp = Campaign(
        imu_serial=imu_serial, imu_model=imu_model, site=site, sample_kind=kind,
        sample_rate_hz=float(rate_hz), plates=plates, noise=declared_noise,
        initial_calibration=Calibration.nominal() if initial is None else initial,
        datasets=tuple(datasets), plan=plan_obj, thermal=thermal,
    )
    return SimulatedCampaign(camp, truth, tuple(infos), plan if isinstance(plan, str)
                             else plan.name)
