"""The live, stateful IMU behind the simulated serial and CAN devices.

It is the offline simulator's truth and sensor-error chain (:mod:`solver.simulator`) made a
stream: driven by the caller (no clock), it keeps its attitude, the plan's progress and the
noise state from one ``generate`` call to the next, so a stream cut into any chunks gives
the same samples.  It lives with the simulated hardware, not in the solver, because it has
state and follows an operator (``sit``, ``start_motion``, ``move_now``).
"""

from __future__ import annotations

import numpy as np

from solver.campaign import TABLE1_NOISE, NoiseModel
from solver.earth import Site
from solver.io.plan import get_plan
from solver.model import Calibration
from solver.motion import Rotate, Trajectory
from solver.plans import DatasetPlan, Plan, plan_plates
from solver.plates import PLATES, Plate
from solver.rotation import exp_so3
from solver.sensor_errors import BiasInstability, Quantization, SensorErrors
from solver.sim_truth import ThermalTruth, check_kind_rate
from solver.simulator import DEFAULT_SITE, default_truth


class SimulatedImu:
    """The IMU behind the simulated serial/CAN devices: pure, driven by the caller (no clock).

    It starts at rest on the plate of the plan's first dataset.  ``sit(plate)`` puts it at
    rest on a plate (new plate error), ``start_motion()`` runs the next motion the plan has
    for the current plate (ending back on the plate, then resting), ``move_now()`` is an
    unrequested 1-degree there-and-back bump.  ``generate(n)`` returns n raw SI samples of its
    kind and advances ``device_time`` by n/rate_hz; the output does not depend on how a stream
    is cut into chunks (truth from integer sample indices, noise drawn in sample order).
    """

    BUMP_ANGLE = np.radians(1.0)
    BUMP_S = 0.5  # each way

    def __init__(
        self,
        site: Site | None = None,
        truth: Calibration | None = None,
        sample_kind: str = "rate",
        rate_hz: float = 1000.0,
        noise: NoiseModel | None = TABLE1_NOISE,
        seed: int = 0,
        plan: str | Plan = "standard",
        bias_instability: BiasInstability | None = None,
        quantization: Quantization | None = None,
        temperature_c: float = 40.0,
        temperature_ramp_c_per_h: float = 0.0,
        thermal_truth: ThermalTruth | None = None,
    ) -> None:
        check_kind_rate(sample_kind, rate_hz)
        # the IMU's temperature: temperature_c at device time 0, ramping linearly; with
        # thermal_truth the true calibration follows it sample by sample
        self.temperature_c = float(temperature_c)
        self.temperature_ramp_c_per_h = float(temperature_ramp_c_per_h)
        self.thermal_truth = thermal_truth
        self.site = DEFAULT_SITE if site is None else site
        self.sample_kind, self.rate_hz, self.noise = sample_kind, float(rate_hz), noise
        self.plan: tuple[DatasetPlan, ...] = get_plan(plan)
        self.plates: dict[str, Plate] = {**PLATES, **plan_plates(self.plan)}
        # Child 0 is simulate_campaign's truth stream: the same seed gives the same truth.
        s_truth, s_plate, s_sensor = np.random.SeedSequence(int(seed)).spawn(3)
        self.truth = default_truth(np.random.default_rng(s_truth)) if truth is None else truth
        self._rng_plate = np.random.default_rng(s_plate)
        self._errors = SensorErrors(
            self.truth, sample_kind, rate_hz, noise, np.random.default_rng(s_sensor),
            bias_instability, quantization,
        )
        self._k = 0  # samples generated so far
        self._done = [False] * len(self.plan)
        self._bumps = 0
        self.round = 0  # completed passes through the plan
        self._start(Trajectory(np.eye(3), ()), None)
        self.sit(self.plan[0].plate.name)

    # --- state ------------------------------------------------------------------------------
    @property
    def device_time(self) -> float:
        return self._k / self.rate_hz

    @property
    def plate(self) -> str:
        return self._plate

    @property
    def plate_error(self) -> np.ndarray:
        return self._eps.copy()

    @property
    def moving(self) -> bool:
        return (self._k - self._k0) / self.rate_hz < self._traj.duration - 1e-12

    @property
    def motion(self) -> str | None:
        """Name of the current (or last, until the next sit) motion; None at plain rest."""
        return self._motion

    def campaign_fields(self, rate_hz: float | None = None, serial: str = "SIM-1",
                        model: str = "simulated FOG/Q-Flex") -> dict:
        """campaign.json fields (without ``datasets``) describing this simulated IMU: its
        site, plates, sample kind and rate, Table-1 noise and a nominal initial calibration
        (what a bench script posts to ``/api/campaigns``)."""
        s = self.site
        return {
            "imu": {"serial": serial, "model": model},
            "site": {"latitude_deg": s.latitude_deg, "longitude_deg": s.longitude_deg,
                     "height_m": s.height_m},
            "sample_kind": self.sample_kind,
            "sample_rate_hz": float(self.rate_hz if rate_hz is None else rate_hz),
            "plates": {n: {"roll_deg": p.roll_deg, "pitch_deg": p.pitch_deg,
                           "yaw_deg": p.yaw_deg} for n, p in self.plates.items()},
            "noise": TABLE1_NOISE.to_human(),
            "initial_calibration": Calibration.nominal().to_dict(),
        }

    def expected_next(self) -> tuple[str, str]:
        """(plate, motion name) of the next dataset the plan wants."""
        i = self._next_index()
        return self.plan[i].plate.name, self.plan[i].name

    def _next_index(self, plate: str | None = None) -> int:
        if all(self._done):
            return 0 if plate is None or self.plan[0].plate.name == plate else -1
        for i, (dp, done) in enumerate(zip(self.plan, self._done, strict=True)):
            if not done and (plate is None or dp.plate.name == plate):
                return i
        return -1

    def _require_still(self, action: str) -> None:
        if self.moving:
            end = self._k0 / self.rate_hz + self._traj.duration
            raise RuntimeError(
                f"cannot {action} while moving (motion {self._motion!r} runs until device "
                f"time {end:.3f} s)"
            )

    # --- actions ----------------------------------------------------------------------------
    def sit(self, plate: str) -> None:
        """At rest on ``plate``, with a new plate-repeatability error."""
        if plate not in self.plates:
            raise ValueError(f"unknown plate {plate!r}; allowed plates: {sorted(self.plates)}")
        self._require_still(f"sit on plate {plate!r}")
        sigma = 0.0 if self.noise is None else self.noise.plate_sigma
        self._eps = self._rng_plate.standard_normal(3) * sigma
        self._plate = plate
        self._C = exp_so3(self._eps) @ self.plates[plate].C_nb
        self._start(Trajectory(self._C, ()), None)

    def start_motion(self, motion: DatasetPlan | None = None) -> str:
        """Run ``motion`` (a campaign plan's step: what the technician was told to do), else
        the own plan's next motion for the current plate; returns its name."""
        self._require_still("start a motion")
        if motion is not None:
            self._start(Trajectory(self._C, motion.motion), motion.name)
            return motion.name
        if all(self._done):
            self._done = [False] * len(self.plan)
            self.round += 1
        i = self._next_index(self._plate)
        if i < 0:
            plate, name = self.expected_next()
            raise RuntimeError(
                f"the plan has no pending motion for plate {self._plate!r}; it wants "
                f"{name!r} on plate {plate!r} next"
            )
        self._done[i] = True
        dp = self.plan[i]
        self._start(Trajectory(self._C, dp.motion), dp.name)
        return dp.name

    def move_now(self) -> str:
        """An unrequested bump: 1 degree about a body axis and back in 1 s."""
        self._require_still("bump")
        axis = "xyz"[self._bumps % 3]
        self._bumps += 1
        a, T = self.BUMP_ANGLE, self.BUMP_S
        segs = (Rotate(axis, a, T), Rotate(axis, -a, T))
        self._start(Trajectory(self._C, segs), f"bump-{axis}")
        return f"bump-{axis}"

    def _start(self, traj: Trajectory, name: str | None) -> None:
        self._traj, self._k0, self._motion = traj, self._k, name

    def temperature_at(self, k: np.ndarray) -> np.ndarray:
        """IMU temperature [deg C] at sample indices ``k`` (device time k / rate_hz)."""
        t = np.asarray(k, dtype=float) / self.rate_hz
        return self.temperature_c + self.temperature_ramp_c_per_h * t / 3600.0

    def generate(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Next n raw samples (gyro (n,3), accel (n,3)) of the IMU's kind, SI units."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"generate: n must be a non-negative integer, got {n!r}")
        n = int(n)
        rows = None if self.thermal_truth is None else self.thermal_truth.vectors(
            self.truth, self.temperature_at(np.arange(self._k, self._k + n)))
        out = self._errors.sample(self._traj, self.site, n, self._k - self._k0, truth_rows=rows)
        self._k += n
        return out
