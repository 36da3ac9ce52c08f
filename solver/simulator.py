"""Simulated plate-to-plate datasets and campaigns: exact truth, inverted calibration, noise.

The truth is :mod:`solver.sim_truth`, the sensor errors :mod:`solver.sensor_errors`; this
module puts them together into datasets with a known truth.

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
from typing import TYPE_CHECKING

import numpy as np

from solver.campaign import TABLE1_NOISE, Campaign, Dataset, NoiseModel
from solver.earth import Site
from solver.io.plan import builtin_plan, get_plan
from solver.model import Calibration
from solver.motion import Rest, Rotate, Segment, Trajectory
from solver.plans import REST_S, Plan, plan_plates
from solver.plates import Plate
from solver.rotation import exp_so3
from solver.sensor_errors import BiasInstability, BiasRandomWalk, Quantization, SensorErrors
from solver.sim_truth import ThermalTruth, check_kind_rate
from solver.thermal import ThermalOptions
from solver.units import ARCSEC, DEG_PER_H, MM, PPM, UG

if TYPE_CHECKING:
    from typing_extensions import TypeIs  # typing.TypeIs is Python 3.13

DEFAULT_SITE = Site(latitude_deg=35.7, longitude_deg=51.4, height_m=1200.0)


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


def n_samples(duration: float, sample_kind: str, rate_hz: float) -> int:
    """Rows covering ``duration``: rate kind t = 0..(N-1)h, increment kind (0, N h]."""
    m = int(np.ceil(duration * rate_hz - 1e-6))
    return m + 1 if sample_kind == "rate" else m


def simulate_dataset(
    name: str,
    plate: Plate,
    motion: Sequence[Segment],
    site: Site,
    truth: Calibration,
    sample_kind: str,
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
    check_kind_rate(sample_kind, rate_hz)
    rng_plate, rng_sensor = rng.spawn(2)
    sigma_p = 0.0 if noise is None else noise.plate_sigma
    eps = rng_plate.standard_normal(3) * sigma_p
    C0 = exp_so3(eps) @ (plate if true_plate is None else true_plate).C_nb
    lock = () if end_lock_error is None else (
        Rotate(end_lock_error[0], end_lock_error[1] * ARCSEC, 0.25),)
    traj = Trajectory(C0, (Rest(rest_s), *motion, *lock,
                           Rest(rest_s if rest_end_s is None else rest_end_s)))
    n = n_samples(traj.duration, sample_kind, rate_hz)
    errs = SensorErrors(truth, sample_kind, rate_hz, noise, rng_sensor, bias_instability,
                        quantization, bias_random_walk)
    temp = None
    if temperature is not None:
        t = (np.arange(n) + (1.0 if sample_kind == "increment" else 0.0)) / rate_hz
        temp = temperature[0] + temperature[1] * t / 3600.0
    elif thermal_truth is not None:
        raise ValueError("thermal_truth needs a temperature (start deg C, ramp deg C/h)")
    rows = None
    if thermal_truth is not None:
        assert temp is not None  # a thermal truth without a temperature is refused above
        rows = thermal_truth.vectors(truth, temp)
    g_raw, a_raw = errs.sample(traj, site, n, truth_rows=rows)
    ds = Dataset(name=name, plate=plate.name, sample_kind=sample_kind, rate_hz=float(rate_hz),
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


def _one_temperature(temperature_c: float | Sequence[float]) -> TypeIs[float]:
    """Whether ``temperature_c`` is one start temperature (a scalar as numpy sees it), ramped
    on across the campaign, rather than one per dataset."""
    return bool(np.isscalar(temperature_c))


def simulate_campaign(
    plan: str | Plan = "standard",
    seed: int = 0,
    rate_hz: float = 100.0,
    sample_kind: str = "rate",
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
    check_kind_rate(sample_kind, rate_hz)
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
    if temperature_c is not None and not _one_temperature(temperature_c) and \
            len(temperature_c) != len(datasets_plan):
        raise ValueError(f"temperature_c: one start temperature per dataset "
                         f"({len(datasets_plan)}), got {len(temperature_c)}")
    for i, (dp, s) in enumerate(zip(datasets_plan, ss_ds, strict=True)):
        temp = None
        if temperature_c is not None:
            start = (float(temperature_c) + temperature_ramp_c_per_h * elapsed / 3600.0
                     if _one_temperature(temperature_c) else float(temperature_c[i]))
            temp = (start, float(temperature_ramp_c_per_h))
        p = dp.plate
        off = offsets.get(p.name)
        true_plate = None if off is None else Plate(
            p.name, p.roll_deg + off[0] / 3600.0, p.pitch_deg + off[1] / 3600.0,
            p.yaw_deg + off[2] / 3600.0)
        ds, info = simulate_dataset(
            f"ds{i + 1:02d}.csv", p, dp.motion, physics, truth, sample_kind, rate_hz, noise,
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
        imu_serial=imu_serial, imu_model=imu_model, site=site, sample_kind=sample_kind,
        sample_rate_hz=float(rate_hz), plates=plates, noise=declared_noise,
        initial_calibration=Calibration.nominal() if initial is None else initial,
        datasets=tuple(datasets), plan=plan_obj, thermal=thermal,
    )
    return SimulatedCampaign(camp, truth, tuple(infos), plan if isinstance(plan, str)
                             else plan.name)
