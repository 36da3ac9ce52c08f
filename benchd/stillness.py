"""Streaming stillness detector over batches of :data:`drivers.frames.SAMPLE_DTYPE` samples.

Samples are averaged into blocks of ``block_s`` (default 0.1 s); a verdict is made at the end
of every block over the last ``window_s`` (default 1 s) of blocks.  The window is *still*
when all of these hold (rates: increments are divided by the sample interval first):

* | |mean w| - Earth rate | <= ``gyro_tol``   (default 5e-4 rad/s, ~100 deg/h: room for an
  uncalibrated FOG's bias, far below any hand-held rotation);
* | |mean f| - local gravity | <= ``accel_tol`` (default 0.05 m/s^2, ~5 mg);
* the spread (standard deviation across blocks, worst axis) of the block means is at most
  ``gyro_spread_max`` (1e-4 rad/s) and ``accel_spread_max`` (0.02 m/s^2).

Block means make the variance test independent of the sample rate: with Table-1 noise
(ARW 0.01 deg/sqrt(h), VRW 0.05 m/s/sqrt(h)) a 0.1 s block mean has sigma 9e-6 rad/s and
2.6e-3 m/s^2 at any rate, ~10x and ~8x below the limits, while a hand-held move swings the
block means by 1e-2 rad/s and 0.1 m/s^2 or more.

A verdict carries the device time of the window end and ``still_for``, the device time since
the start of the first window of the current unbroken still run (for the countdown); it
converts to the protocol's :class:`benchd.protocol.Stillness` event.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from benchd.protocol import Stillness
from solver.campaign import SAMPLE_KINDS
from solver.earth import OMEGA_IE, Site


@dataclass(frozen=True)
class StillnessConfig:
    window_s: float = 1.0
    block_s: float = 0.1
    gyro_tol: float = 5e-4  # rad/s
    accel_tol: float = 0.05  # m/s^2
    gyro_spread_max: float = 1e-4  # rad/s
    accel_spread_max: float = 0.02  # m/s^2

    def __post_init__(self) -> None:
        for name in ("window_s", "block_s", "gyro_tol", "accel_tol", "gyro_spread_max",
                     "accel_spread_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"stillness.{name} must be a positive number, got {v!r}")
        if self.window_s < 2 * self.block_s:
            raise ValueError(
                f"stillness.window_s ({self.window_s}) must be at least two blocks "
                f"(2 x block_s = {2 * self.block_s})"
            )


@dataclass(frozen=True)
class Verdict:
    t: float  # device time of the window end [s]
    still: bool
    still_for: float  # [s], 0 when moving
    gyro_norm: float  # |mean w| over the window [rad/s]
    accel_norm: float  # |mean f| over the window [m/s^2]
    gyro_spread: float  # worst-axis std of block means [rad/s]
    accel_spread: float  # [m/s^2]

    def as_event(self) -> Stillness:
        return Stillness(self.t, self.still, self.still_for)

    def to_dict(self) -> dict[str, float | bool]:
        return {
            "t": self.t, "still": self.still, "still_for": self.still_for,
            "gyro_norm": self.gyro_norm, "accel_norm": self.accel_norm,
            "gyro_spread": self.gyro_spread, "accel_spread": self.accel_spread,
        }


class StillnessDetector:
    """Feed batches in device-time order; each call returns the verdicts of completed blocks.

    ``gravity`` [m/s^2] and ``earth_rate`` [rad/s] are the magnitudes expected at rest
    (:meth:`for_site` takes them from a :class:`solver.earth.Site`).
    """

    def __init__(
        self, rate_hz: float, sample_kind: str, gravity: float, earth_rate: float = OMEGA_IE,
        config: StillnessConfig | None = None,
    ) -> None:
        if sample_kind not in SAMPLE_KINDS:
            raise ValueError(
                f"sample kind must be one of {SAMPLE_KINDS}, got {sample_kind!r}"
            )
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        self.config = config or StillnessConfig()
        self.rate_hz = float(rate_hz)
        self.sample_kind = sample_kind
        self.gravity = float(gravity)
        self.earth_rate = float(earth_rate)
        self.block_n = max(1, int(round(self.config.block_s * self.rate_hz)))
        self.window_blocks = max(2, int(round(self.config.window_s / self.config.block_s)))
        self.last: Verdict | None = None
        self.reset()

    @classmethod
    def for_site(
        cls, site: Site, rate_hz: float, sample_kind: str, config: StillnessConfig | None = None
    ) -> StillnessDetector:
        return cls(rate_hz, sample_kind, site.gravity, OMEGA_IE, config)

    def reset(self) -> None:
        """Forget everything (e.g. after a device reconnect or a time jump)."""
        self._pend_t = np.zeros(0)
        self._pend_g = np.zeros((0, 3))
        self._pend_a = np.zeros((0, 3))
        k = self.window_blocks - 1
        self._blk_t0 = np.zeros(0)  # start time of the last k blocks
        self._blk_g = np.zeros((0, 3))
        self._blk_a = np.zeros((0, 3))
        self._k = k
        self._still_since: float | None = None
        self._t_last: float | None = None
        self.last = None

    def feed(self, samples: np.ndarray) -> list[Verdict]:
        """A batch of SAMPLE_DTYPE records (fields ``t_device``, ``gyro``, ``accel``)."""
        return self.feed_arrays(samples["t_device"], samples["gyro"], samples["accel"])

    def feed_arrays(self, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> list[Verdict]:
        t = np.asarray(t, dtype=float).ravel()
        g = np.asarray(gyro, dtype=float).reshape(-1, 3)
        a = np.asarray(accel, dtype=float).reshape(-1, 3)
        if not (t.size == g.shape[0] == a.shape[0]):
            raise ValueError(f"t, gyro, accel lengths differ: {t.size}, {g.shape}, {a.shape}")
        if t.size == 0:
            return []
        if self._t_last is not None and t[0] < self._t_last:
            self.reset()  # device restart: the old window says nothing about the new data
        self._t_last = float(t[-1])
        if self.sample_kind == "increment":
            g = g * self.rate_hz
            a = a * self.rate_hz
        pt = np.concatenate([self._pend_t, t])
        pg = np.concatenate([self._pend_g, g])
        pa = np.concatenate([self._pend_a, a])
        nb = pt.size // self.block_n
        used = nb * self.block_n
        self._pend_t, self._pend_g, self._pend_a = pt[used:], pg[used:], pa[used:]
        if nb == 0:
            return []
        bt0 = pt[:used:self.block_n]
        if self.sample_kind == "increment":
            bt0 = bt0 - 1.0 / self.rate_hz  # an increment covers the interval before its t
        bt1 = pt[self.block_n - 1:used:self.block_n]
        bg = pg[:used].reshape(nb, self.block_n, 3).mean(axis=1)
        ba = pa[:used].reshape(nb, self.block_n, 3).mean(axis=1)
        all_t0 = np.concatenate([self._blk_t0, bt0])
        all_g = np.concatenate([self._blk_g, bg])
        all_a = np.concatenate([self._blk_a, ba])
        keep = self._k
        self._blk_t0, self._blk_g, self._blk_a = all_t0[-keep:], all_g[-keep:], all_a[-keep:]
        w = self.window_blocks
        if all_t0.size < w:
            return []
        # Windows ending at each new block that has a full window behind it.
        wg = sliding_window_view(all_g, w, axis=0)  # (m, 3, w)
        wa = sliding_window_view(all_a, w, axis=0)
        m = wg.shape[0]
        ends = bt1[nb - m:]
        starts = all_t0[: m]
        gnorm = np.linalg.norm(wg.mean(axis=2), axis=1)
        anorm = np.linalg.norm(wa.mean(axis=2), axis=1)
        gspread = wg.std(axis=2).max(axis=1)
        aspread = wa.std(axis=2).max(axis=1)
        c = self.config
        still = (
            (np.abs(gnorm - self.earth_rate) <= c.gyro_tol)
            & (np.abs(anorm - self.gravity) <= c.accel_tol)
            & (gspread <= c.gyro_spread_max)
            & (aspread <= c.accel_spread_max)
        )
        out = []
        for i in range(m):  # ~10 verdicts per second: a plain loop is cheap
            if still[i]:
                if self._still_since is None:
                    self._still_since = float(starts[i])
                still_for = float(ends[i]) - self._still_since
            else:
                self._still_since = None
                still_for = 0.0
            out.append(Verdict(float(ends[i]), bool(still[i]), still_for, float(gnorm[i]),
                               float(anorm[i]), float(gspread[i]), float(aspread[i])))
        self.last = out[-1]
        return out
