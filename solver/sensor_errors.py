"""The sensor errors of a simulated IMU: white noise, bias instability, bias random walk and
quantization, added to the true samples (:mod:`solver.sim_truth`) before the truth
calibration is inverted.

:class:`SensorErrors` is stateful and draws in sample order, so any chunking of the same
stream gives identical output (the streaming simulated IMU relies on it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from solver.campaign import NoiseModel
from solver.earth import Site
from solver.model import Calibration
from solver.motion import Trajectory
from solver.sim_truth import (
    check_kind_rate,
    invert_rows,
    invert_rows_varying,
    rows_times,
    true_increments,
    true_samples,
)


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
        sample_kind: str,
        rate_hz: float,
        noise: NoiseModel | None,
        rng: np.random.Generator,
        bias_instability: BiasInstability | None = None,
        quantization: Quantization | None = None,
        bias_random_walk: BiasRandomWalk | None = None,
    ) -> None:
        check_kind_rate(sample_kind, rate_hz)
        if quantization is not None and sample_kind != "increment":
            raise ValueError("quantization applies to the 'increment' sample kind only")
        self.truth, self.sample_kind, self.rate_hz = truth, sample_kind, float(rate_hz)
        self.h = 1.0 / self.rate_hz
        self.noise, self.bias_instability, self.quantization = noise, bias_instability, quantization
        # Separate streams: adding an option never changes the white noise of a seed.
        self._rng_white, self._rng_gm, self._rng_rw = rng.spawn(3)
        self.bias_random_walk = bias_random_walk
        self._rw_state: np.ndarray | None = None
        per = np.sqrt(self.h) if sample_kind == "increment" else np.sqrt(self.rate_hz)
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
        if self.sample_kind == "rate":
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
            dx = dx + self._gauss_markov(n) * (self.h if self.sample_kind == "increment" else 1.0)
        if self.bias_random_walk is not None:
            dx = dx + self._random_walk(n) * (self.h if self.sample_kind == "increment" else 1.0)
        if integrated:
            # The noise through the model's linear part (the nominal truth's matrices: a
            # temperature-dependent part changes them by ppm, negligible for the noise).
            Mi = np.linalg.inv(self.truth.gyro_matrix).T
            Ai = np.linalg.inv(self.truth.accel_matrix).T
            g = x[:, :3] + rows_times(dx[:, :3], Mi)
            a = x[:, 3:] + rows_times(dx[:, 3:], Ai)
        elif truth_rows is None:
            g, a = invert_rows(self.truth, dx[:, :3], dx[:, 3:], self.sample_kind, self.h)
        else:
            g, a = invert_rows_varying(truth_rows, dx[:, :3], dx[:, 3:], self.sample_kind, self.h)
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
        step = np.sqrt(self.h) * np.hstack([rw.gyro_k, rw.accel_k])  # tuples after __post_init__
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
