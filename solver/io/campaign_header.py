"""The header of a campaign.json document: everything but its datasets, as a typed value.

:class:`CampaignHeader` is parsed from a ``benchd-campaign/1`` document (a campaign
directory's campaign.json, or the daemon's stored campaign spec, which has no datasets)
with the same checks and messages as the whole file; :meth:`CampaignHeader.campaign`
joins it to the datasets.  Reading the directory and its files is
:mod:`solver.io.campaign_directory`'s job; this module reads no file.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from solver.campaign import BIAS_NOISE_KEYS, SAMPLE_KINDS, Campaign, Dataset, NoiseModel
from solver.earth import Site
from solver.io.fields import (
    CampaignError,
    json_object,
    number,
    optional_number,
    optional_numbers,
    string,
)
from solver.model import Calibration
from solver.plates import Plate

if TYPE_CHECKING:
    from solver.plans import Plan
    from solver.thermal import ThermalOptions

FORMAT = "benchd-campaign/1"
CAMPAIGN_FILE = "campaign.json"
T = TypeVar("T")


@dataclass(frozen=True)
class CampaignHeader:
    """campaign.json's fields but the datasets (the :class:`~solver.campaign.Campaign`
    fields but ``datasets``)."""

    imu_serial: str
    imu_model: str
    site: Site
    sample_kind: str
    sample_rate_hz: float
    plates: Mapping[str, Plate]
    noise: NoiseModel
    initial_calibration: Calibration
    plan: Plan | None = None
    thermal: ThermalOptions | None = None
    noise_report: Mapping[str, Any] | None = None  # compact benchd-noise/1 report

    @classmethod
    def from_document(cls, doc: Any, where: str = CAMPAIGN_FILE) -> CampaignHeader:
        """The header of a campaign.json document (its ``datasets`` are not looked at; a
        ``noise_report`` must be inline, see :func:`resolve_noise_report`)."""
        return parse_header(doc, where, lambda plates: None)[0]

    @classmethod
    def from_spec(cls, spec: Any, where: str = "campaign") -> CampaignHeader:
        """The header of a campaign spec the daemon stored (campaign.json's fields without
        ``datasets``; ``format``, checked when the spec was stored, is not read again)."""
        return parse_header(spec, where, lambda plates: None, check_format=False)[0]

    def plate(self, name: Any, where: str) -> Plate:
        """The plate a dataset names (``where``: the dataset, e.g. ``campaign.datasets[0]``)."""
        if name not in self.plates:
            raise CampaignError(f"{where}.plate: unknown plate {name!r}; plates are "
                                f"{sorted(self.plates)}")
        return self.plates[name]

    def campaign(self, datasets: Sequence[Dataset]) -> Campaign:
        """The solver campaign of these datasets (in memory, or read when visited)."""
        return Campaign(
            imu_serial=self.imu_serial, imu_model=self.imu_model, site=self.site,
            sample_kind=self.sample_kind, sample_rate_hz=self.sample_rate_hz,
            plates=self.plates, noise=self.noise, initial_calibration=self.initial_calibration,
            datasets=datasets, plan=self.plan, thermal=self.thermal,
            noise_report=self.noise_report,
        )


def parse_header(doc: Any, where: str, datasets: Callable[[Mapping[str, Plate]], T], *,
                 check_format: bool = True) -> tuple[CampaignHeader, T]:
    """The header and what ``datasets(plates)`` reads of the document's datasets, checked
    in the order of the file's fields (so a file with several faults always reports the
    same one first)."""
    if not isinstance(doc, Mapping):
        raise CampaignError(f"{where}: expected a JSON object at the top level")
    fmt = doc.get("format")
    if check_format and fmt != FORMAT:
        raise CampaignError(f"{where}.format: expected {FORMAT!r}, got {fmt!r}")
    imu = json_object(doc, "imu", where)
    site = parse_site(json_object(doc, "site", where), f"{where}.site")
    sample_kind = doc.get("sample_kind")
    if sample_kind not in SAMPLE_KINDS:
        raise CampaignError(f"{where}.sample_kind: expected one of {list(SAMPLE_KINDS)}, "
                            f"got {sample_kind!r}")
    rate = number(doc, "sample_rate_hz", where, positive=True)
    plates = parse_plates(json_object(doc, "plates", where), where)
    noise_d = json_object(doc, "noise", where)
    noise = parse_noise(noise_d, f"{where}.noise")
    if doc.get("noise_report") is not None:
        relock = optional_number(noise_d, "relock_repeatability_arcsec", f"{where}.noise",
                                 nonnegative=True)
        noise = parse_noise_report_field(doc["noise_report"], noise_d, f"{where}.noise_report",
                                         relock or 0.0)
    if "initial_calibration" not in doc:
        raise CampaignError(f"{where}.initial_calibration: missing (expected a CAL object)")
    initial = parse_calibration(doc["initial_calibration"], f"{where}.initial_calibration")
    read = datasets(plates)
    header = CampaignHeader(
        plan=parse_campaign_plan(doc["plan"], plates, f"{where}.plan") if "plan" in doc else None,
        thermal=parse_thermal(doc.get("thermal"), f"{where}.thermal"),
        noise_report=compact_noise_report(doc.get("noise_report")),
        imu_serial=string(imu, "serial", f"{where}.imu"),
        imu_model=string(imu, "model", f"{where}.imu"),
        site=site, sample_kind=str(sample_kind), sample_rate_hz=rate, plates=plates, noise=noise,
        initial_calibration=initial,
    )
    return header, read


def parse_plates(plates_d: Mapping[str, Any], where: str) -> dict[str, Plate]:
    """``plates``: {name: {roll_deg, pitch_deg, yaw_deg, optional sigma_arcsec [3]}}."""
    if not plates_d:
        raise CampaignError(f"{where}.plates: at least one plate pose is required")
    plates: dict[str, Plate] = {}
    for name, pose in plates_d.items():
        pw = f"{where}.plates.{name}"
        if not name:
            raise CampaignError(f"{where}.plates: plate names must be non-empty")
        if not isinstance(pose, Mapping):
            raise CampaignError(f"{pw}: expected an object with roll_deg, pitch_deg, yaw_deg")
        sig = optional_numbers(pose, "sigma_arcsec", pw, 3, nonnegative=True)
        if sig is not None and min(sig) <= 0.0:
            raise CampaignError(f"{pw}.sigma_arcsec: each 1 sigma must be > 0 (omit the field "
                                f"for an exact pose), got {list(sig)}")
        plates[name] = Plate(name, number(pose, "roll_deg", pw), number(pose, "pitch_deg", pw),
                             number(pose, "yaw_deg", pw),
                             None if sig is None else (sig[0], sig[1], sig[2]))
    return plates


def parse_noise(noise_d: Mapping[str, Any], nw: str) -> NoiseModel:
    """``noise``: ARW, VRW, plate (and re-lock) repeatability, optional bias terms."""
    # ARW and VRW must be > 0: the solver weights every dataset by this noise model, and a
    # zero white-noise level would make its end-error covariance singular.
    noise = NoiseModel.from_human(
        number(noise_d, "arw_deg_per_sqrt_h", nw, positive=True),
        number(noise_d, "vrw_m_per_s_per_sqrt_h", nw, positive=True),
        number(noise_d, "plate_repeatability_arcsec", nw, nonnegative=True),
    )
    relock = optional_number(noise_d, "relock_repeatability_arcsec", nw, nonnegative=True)

    def bias(name: str) -> tuple[float, float, float]:  # absent: not modelled
        key, unit = BIAS_NOISE_KEYS[name]
        v = optional_numbers(noise_d, key, nw, 3, nonnegative=True)
        return (0.0, 0.0, 0.0) if v is None else (v[0] * unit, v[1] * unit, v[2] * unit)

    return NoiseModel(noise.arw, noise.vrw, noise.plate_sigma,
                      relock * np.pi / 648000.0 if relock else 0.0,
                      gyro_bias_instability=bias("gyro_bias_instability"),
                      gyro_rate_random_walk=bias("gyro_rate_random_walk"),
                      accel_bias_instability=bias("accel_bias_instability"),
                      accel_random_walk=bias("accel_random_walk"))


def parse_site(site_d: Mapping[str, Any], where: str) -> Site:
    """site: latitude_deg, longitude_deg, height_m; optional gravity_m_s2 (surveyed),
    gravity_sigma_mgal, deflection_arcsec [xi, eta]."""
    lat = number(site_d, "latitude_deg", where)
    if not -90.0 <= lat <= 90.0:
        raise CampaignError(f"{where}.latitude_deg: must be within [-90, 90], got {lat}")
    g = optional_number(site_d, "gravity_m_s2", where, positive=True)
    if g is not None and not 9.7 <= g <= 9.9:
        raise CampaignError(f"{where}.gravity_m_s2: expected a surveyed gravity magnitude "
                            f"within [9.7, 9.9] m/s^2, got {g}")
    defl = optional_numbers(site_d, "deflection_arcsec", where, 2)
    return Site(lat, number(site_d, "longitude_deg", where), number(site_d, "height_m", where),
                gravity_m_s2=g,
                gravity_sigma_mgal=optional_number(site_d, "gravity_sigma_mgal", where,
                                                   nonnegative=True),
                deflection_arcsec=None if defl is None else (defl[0], defl[1]))


def site_to_dict(s: Site) -> dict[str, Any]:
    out: dict[str, Any] = {"latitude_deg": float(s.latitude_deg),
                           "longitude_deg": float(s.longitude_deg), "height_m": float(s.height_m)}
    if s.gravity_m_s2 is not None:
        out["gravity_m_s2"] = float(s.gravity_m_s2)
    if s.gravity_sigma_mgal is not None:
        out["gravity_sigma_mgal"] = float(s.gravity_sigma_mgal)
    if s.deflection_arcsec is not None:
        out["deflection_arcsec"] = [float(x) for x in s.deflection_arcsec]
    return out


def parse_calibration(d: Any, where: str) -> Calibration:
    try:
        return Calibration.from_dict(d, where=where)
    except ValueError as err:
        raise CampaignError(str(err)) from None


def parse_thermal(d: Any, where: str) -> ThermalOptions | None:
    """The optional ``thermal`` object: ``{"order": 1 | 2, "reference_temp_c": number
    (optional), "min_span_c": number > 0 (optional)}``; None when absent."""
    from solver.thermal import ORDERS, ThermalOptions

    if d is None:
        return None
    if not isinstance(d, Mapping):
        raise CampaignError(f"{where}: expected an object {{\"order\": 1, "
                            '"reference_temp_c": 25}')
    extra = set(d) - {"order", "reference_temp_c", "min_span_c"}
    if extra:
        raise CampaignError(f"{where}: unknown field(s) {sorted(extra)}; allowed order, "
                            "reference_temp_c, min_span_c")
    order = d.get("order", 1)
    if isinstance(order, bool) or order not in ORDERS:
        raise CampaignError(f"{where}.order: expected one of {list(ORDERS)}, got {order!r}")
    t0 = optional_number(d, "reference_temp_c", where)
    if t0 is not None and not -100.0 <= t0 <= 200.0:
        raise CampaignError(f"{where}.reference_temp_c: expected deg C within [-100, 200], "
                            f"got {t0}")
    span = optional_number(d, "min_span_c", where, positive=True)
    return ThermalOptions(int(order), t0, *([] if span is None else [span]))


def compact_noise_report(rep: Any) -> dict[str, Any] | None:
    if not isinstance(rep, Mapping):
        return None
    # Imported only when a report is there: solver.noise brings scipy.stats (~50 MB resident),
    # which a solve's 300 MB budget cannot carry for nothing (issue 15).
    from solver.noise import compact_report

    return compact_report(dict(rep))


def parse_noise_report_field(rep: Any, noise_d: Mapping[str, Any], where: str,
                             relock_arcsec: float) -> NoiseModel:
    """The optional ``noise_report``: a ``benchd-noise/1`` document (inline; a file
    reference has been read by :func:`read_campaign`).  It gives ARW, VRW and the bias terms;
    the plate and re-lock repeatability stay those of ``noise``."""
    from solver.noise import noise_model_from_report

    if isinstance(rep, str):
        raise CampaignError(f"{where}: {rep!r} is a file reference, read only from a campaign "
                            "directory; give the benchd-noise/1 document itself here")
    try:
        return noise_model_from_report(rep, float(noise_d["plate_repeatability_arcsec"]),
                                       where, relock_arcsec)
    except ValueError as err:
        raise CampaignError(str(err)) from None


def parse_campaign_plan(doc: Any, plates: Mapping[str, Plate], where: str) -> Plan:
    """The optional ``plan`` field: a ``benchd-plan/1`` document whose plates are campaign
    plates with the same poses."""
    from solver.io.plan import parse_plan

    try:
        plan = parse_plan(doc, where)
    except ValueError as err:
        raise CampaignError(str(err)) from None
    for name, p in plan.plates.items():
        c = plates.get(name)
        if c is None:
            raise CampaignError(f"{where}.plates.{name}: the plan's plate is not a campaign "
                                f"plate; campaign plates are {sorted(plates)}")
        if (c.roll_deg, c.pitch_deg, c.yaw_deg) != (p.roll_deg, p.pitch_deg, p.yaw_deg):
            raise CampaignError(f"{where}.plates.{name}: the plan's pose (roll {p.roll_deg:g}, "
                                f"pitch {p.pitch_deg:g}, yaw {p.yaw_deg:g} deg) differs from the "
                                f"campaign's (roll {c.roll_deg:g}, pitch {c.pitch_deg:g}, yaw "
                                f"{c.yaw_deg:g} deg)")
    return plan
