"""The sections of a solve's result, each a small frozen record that is only data.

Every section is computed once, in the solve (:func:`solver.estimator.solve`), and then only
carried: ``to_dict`` gives its object of the result file ``benchd-result/1`` (the same keys,
in the same order, as the file has always had; docs/formats.md) and ``from_dict`` reads it
back.  ``from_dict`` raises ``KeyError``/``TypeError``/``ValueError`` on a malformed
object; :mod:`solver.io.result` names the field.  Values are kept as the file or the solve
gave them (an integer stays an integer), so that writing a read result gives the same bytes.
Sequences are tuples, so the records compare equal field by field.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

Vec3 = tuple[float, float, float]


def _vec(x: Any) -> tuple[float, ...]:
    if not isinstance(x, (list, tuple)):
        raise TypeError(f"expected a list of numbers, got {x!r}")
    return tuple(x)


def _strings(x: Any) -> tuple[str, ...]:
    if not isinstance(x, (list, tuple)) or not all(isinstance(s, str) for s in x):
        raise TypeError(f"expected a list of strings, got {x!r}")
    return tuple(x)


def _object(x: Any) -> Mapping[str, Any]:
    if not isinstance(x, Mapping):
        raise TypeError(f"expected an object, got {x!r}")
    return x


# --- noise -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class NoiseFigures:
    """A noise model in human units (:meth:`solver.campaign.NoiseModel.to_human`)."""

    arw_deg_per_sqrt_h: float
    vrw_m_per_s_per_sqrt_h: float
    plate_repeatability_arcsec: float
    relock_repeatability_arcsec: float | None = None
    # bias-noise terms that are declared, by their file key (solver.campaign.BIAS_NOISE_KEYS)
    bias_terms: tuple[tuple[str, tuple[float, ...]], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"arw_deg_per_sqrt_h": self.arw_deg_per_sqrt_h,
                               "vrw_m_per_s_per_sqrt_h": self.vrw_m_per_s_per_sqrt_h,
                               "plate_repeatability_arcsec": self.plate_repeatability_arcsec}
        if self.relock_repeatability_arcsec is not None:
            out["relock_repeatability_arcsec"] = self.relock_repeatability_arcsec
        out.update((k, list(v)) for k, v in self.bias_terms)
        return out

    @classmethod
    def from_dict(cls, d: Any) -> NoiseFigures:
        d = _object(d)
        main = ("arw_deg_per_sqrt_h", "vrw_m_per_s_per_sqrt_h", "plate_repeatability_arcsec",
                "relock_repeatability_arcsec")
        return cls(d["arw_deg_per_sqrt_h"], d["vrw_m_per_s_per_sqrt_h"],
                   d["plate_repeatability_arcsec"], d.get("relock_repeatability_arcsec"),
                   tuple((k, _vec(v)) for k, v in d.items() if k not in main))


@dataclass(frozen=True)
class MeasuredNoiseFigures:
    """White noise measured in the rest windows, per axis, with 95 % intervals
    (:meth:`solver.rests.MeasuredNoise.to_human`)."""

    arw_deg_per_sqrt_h: tuple[float, ...]
    vrw_m_per_s_per_sqrt_h: tuple[float, ...]
    arw_interval: tuple[tuple[float, ...], ...]  # (lo, hi) per axis
    vrw_interval: tuple[tuple[float, ...], ...]
    samples_per_axis: int
    rest_windows: int

    def to_dict(self) -> dict[str, Any]:
        return {"arw_deg_per_sqrt_h": list(self.arw_deg_per_sqrt_h),
                "vrw_m_per_s_per_sqrt_h": list(self.vrw_m_per_s_per_sqrt_h),
                "intervals": {"arw_deg_per_sqrt_h": [list(r) for r in self.arw_interval],
                              "vrw_m_per_s_per_sqrt_h": [list(r) for r in self.vrw_interval]},
                "samples_per_axis": self.samples_per_axis, "rest_windows": self.rest_windows}

    @classmethod
    def from_dict(cls, d: Any) -> MeasuredNoiseFigures:
        d = _object(d)
        iv = _object(d["intervals"])
        return cls(_vec(d["arw_deg_per_sqrt_h"]), _vec(d["vrw_m_per_s_per_sqrt_h"]),
                   tuple(_vec(r) for r in iv["arw_deg_per_sqrt_h"]),
                   tuple(_vec(r) for r in iv["vrw_m_per_s_per_sqrt_h"]),
                   d["samples_per_axis"], d["rest_windows"])


REPORT_KEYS = ("source", "dataset_id", "sha256", "duration_s", "warnings")


@dataclass(frozen=True)
class NoiseReportSource:
    """Where a declared noise model came from (campaign.json ``noise_report``)."""

    source: Any = None
    dataset_id: Any = None
    sha256: Any = None
    duration_s: Any = None
    warnings: Any = None

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in REPORT_KEYS}

    @classmethod
    def from_dict(cls, d: Any) -> NoiseReportSource:
        d = _object(d)
        w = d.get("warnings")
        return cls(d.get("source"), d.get("dataset_id"), d.get("sha256"), d.get("duration_s"),
                   tuple(w) if isinstance(w, list) else w)


@dataclass(frozen=True)
class NoiseSection:
    """The noise model the weights used, and what the rest windows say of it."""

    declared: NoiseFigures
    measured: MeasuredNoiseFigures | None
    used: str  # "measured" or "declared"
    warnings: tuple[str, ...]
    from_report: NoiseReportSource | None = None

    def to_dict(self) -> dict[str, Any]:
        out = {"declared": self.declared.to_dict(),
               "measured": None if self.measured is None else self.measured.to_dict(),
               "used": self.used, "warnings": list(self.warnings)}
        if self.from_report is not None:
            out["from_report"] = self.from_report.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: Any) -> NoiseSection:
        d = _object(d)
        m, rep = d.get("measured"), d.get("from_report")
        return cls(NoiseFigures.from_dict(d["declared"]),
                   None if m is None else MeasuredNoiseFigures.from_dict(m), str(d["used"]),
                   _strings(d.get("warnings", [])),
                   None if rep is None else NoiseReportSource.from_dict(rep))


# --- gravity ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class GravitySection:
    """The gravity the solve used and what its uncertainty costs the accel scale factors."""

    value_m_s2: float
    source: str  # "surveyed" or "normal"
    formula: str | None  # the normal gravity formula when not surveyed
    sigma_mgal: float | None  # None: not in the file
    deflection_arcsec: tuple[float, ...] | None
    accel_scale_sigma_ppm: float | None  # None: not in the file

    def to_dict(self) -> dict[str, Any]:
        return {"value_m_s2": self.value_m_s2, "source": self.source, "formula": self.formula,
                "sigma_mgal": self.sigma_mgal,
                "deflection_arcsec": None if self.deflection_arcsec is None else
                list(self.deflection_arcsec),
                "accel_scale_sigma_ppm": self.accel_scale_sigma_ppm}

    @classmethod
    def from_dict(cls, d: Any) -> GravitySection:
        d = _object(d)
        defl = d.get("deflection_arcsec")
        return cls(d["value_m_s2"], str(d["source"]), d.get("formula"), d.get("sigma_mgal"),
                   None if defl is None else _vec(defl), d.get("accel_scale_sigma_ppm"))


# --- thermal coefficients --------------------------------------------------------------------
@dataclass(frozen=True)
class ThermalCoefficient:
    value: float | None  # human units per degC^p; None when not determined
    sigma: float | None
    unit: str
    determined: bool

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "sigma": self.sigma, "unit": self.unit,
                "determined": self.determined}

    @classmethod
    def from_dict(cls, d: Any) -> ThermalCoefficient:
        d = _object(d)
        return cls(d["value"], d["sigma"], str(d["unit"]), bool(d["determined"]))


@dataclass(frozen=True)
class ThermalSection:
    """Temperature coefficients of the 30 parameters (:mod:`solver.thermal`); the solve's
    calibration is then the one at ``reference_temp_c``."""

    order: int
    reference_temp_c: float
    # None/empty only in a hand-made section (the apply command needs only the above and
    # the coefficients)
    span_c: float | None
    min_span_c: float | None
    dataset_mean_temp_c: tuple[float, ...]
    model: str
    # "k1" (and "k2") -> parameter name -> coefficient, in PARAM_NAMES order
    coefficients: tuple[tuple[str, tuple[tuple[str, ThermalCoefficient], ...]], ...]
    notes: tuple[str, ...]

    def coefficient(self, key: str, name: str) -> ThermalCoefficient:
        return dict(dict(self.coefficients)[key])[name]

    def to_dict(self) -> dict[str, Any]:
        return {"order": self.order, "reference_temp_c": self.reference_temp_c,
                "span_c": self.span_c, "min_span_c": self.min_span_c,
                "dataset_mean_temp_c": list(self.dataset_mean_temp_c), "model": self.model,
                "coefficients": {k: {n: c.to_dict() for n, c in block}
                                 for k, block in self.coefficients},
                "notes": list(self.notes)}

    @classmethod
    def from_dict(cls, d: Any) -> ThermalSection:
        d = _object(d)
        coeffs = tuple((str(k), tuple((str(n), ThermalCoefficient.from_dict(c))
                                      for n, c in _object(block).items()))
                       for k, block in _object(d["coefficients"]).items())
        return cls(d["order"], d["reference_temp_c"], d.get("span_c"), d.get("min_span_c"),
                   _vec(d.get("dataset_mean_temp_c", [])), str(d.get("model", "")), coeffs,
                   _strings(d.get("notes", [])))


# --- temperature conditions ------------------------------------------------------------------
@dataclass(frozen=True)
class DatasetTemperature:
    """One dataset's IMU temperature: mean, min, max and least-squares slope."""

    file: str
    mean_c: float
    min_c: float
    max_c: float
    slope_c_per_h: float

    def to_dict(self) -> dict[str, Any]:
        return {"file": self.file, "mean_c": self.mean_c, "min_c": self.min_c,
                "max_c": self.max_c, "slope_c_per_h": self.slope_c_per_h}

    @classmethod
    def from_dict(cls, d: Any) -> DatasetTemperature:
        d = _object(d)
        return cls(str(d["file"]), d["mean_c"], d["min_c"], d["max_c"], d["slope_c_per_h"])


@dataclass(frozen=True)
class TemperatureSection:
    """The IMU's temperature over the campaign (:mod:`solver.temperature`)."""

    per_dataset: tuple[DatasetTemperature, ...]
    span_c: float
    max_span_c: float
    warnings: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"per_dataset": [r.to_dict() for r in self.per_dataset], "span_c": self.span_c,
                "max_span_c": self.max_span_c, "warnings": list(self.warnings)}

    @classmethod
    def from_dict(cls, d: Any) -> TemperatureSection:
        d = _object(d)
        return cls(tuple(DatasetTemperature.from_dict(r) for r in d["per_dataset"]),
                   d["span_c"], d["max_span_c"], _strings(d.get("warnings", [])))


# --- validation ------------------------------------------------------------------------------
@dataclass(frozen=True)
class StaticCheckRecord:
    window_s: tuple[float, ...]  # (start, end) s from the dataset's start
    f_error_ug: float  # mean |f| - g
    w_error_deg_h: float  # mean |w| - Earth rate

    def to_dict(self) -> dict[str, Any]:
        return {"window_s": list(self.window_s), "f_error_ug": self.f_error_ug,
                "w_error_deg_h": self.w_error_deg_h}

    @classmethod
    def from_dict(cls, d: Any) -> StaticCheckRecord:
        d = _object(d)
        return cls(_vec(d["window_s"]), d["f_error_ug"], d["w_error_deg_h"])


@dataclass(frozen=True)
class ValidationRun:
    """One calibration ("initial" or "estimated") navigated over the validation dataset."""

    speed_m_s: tuple[float, ...]  # velocity-error magnitude at ValidationSection.t
    max_speed_m_s: float
    static_checks: tuple[StaticCheckRecord, ...]  # first and last rest


@dataclass(frozen=True)
class ValidationSection:
    """Paper Fig 10-11 on the campaign's longest dataset (:mod:`solver.validation`)."""

    dataset: str
    t: tuple[float, ...]  # s
    initial: ValidationRun
    estimated: ValidationRun

    def runs(self) -> tuple[tuple[str, ValidationRun], ...]:
        return (("initial", self.initial), ("estimated", self.estimated))

    def to_dict(self) -> dict[str, Any]:
        return {"dataset": self.dataset, "t": list(self.t),
                "series": {k: list(r.speed_m_s) for k, r in self.runs()},
                "max_speed_m_s": {k: r.max_speed_m_s for k, r in self.runs()},
                "static_checks": {k: [c.to_dict() for c in r.static_checks]
                                  for k, r in self.runs()}}

    @classmethod
    def from_dict(cls, d: Any) -> ValidationSection:
        d = _object(d)
        series, top, checks = (_object(d[k]) for k in ("series", "max_speed_m_s",
                                                       "static_checks"))
        run = {k: ValidationRun(_vec(series[k]), top[k],
                                tuple(StaticCheckRecord.from_dict(c) for c in checks[k]))
               for k in ("initial", "estimated")}
        return cls(str(d["dataset"]), _vec(d["t"]), run["initial"], run["estimated"])


# --- what was solved, with what --------------------------------------------------------------
@dataclass(frozen=True)
class CampaignSummary:
    """The campaign a result belongs to: IMU, sample kind and rate, dataset count."""

    imu_serial: Any
    imu_model: Any
    sample_kind: str
    sample_rate_hz: float
    datasets: int

    def to_dict(self) -> dict[str, Any]:
        return {"imu": {"serial": self.imu_serial, "model": self.imu_model},
                "sample_kind": self.sample_kind, "sample_rate_hz": self.sample_rate_hz,
                "datasets": self.datasets}

    @classmethod
    def from_dict(cls, d: Any) -> CampaignSummary:
        d = _object(d)
        imu = _object(d["imu"])
        return cls(imu.get("serial"), imu.get("model"), str(d["sample_kind"]),
                   d["sample_rate_hz"], d["datasets"])


@dataclass(frozen=True)
class Software:
    name: str
    version: str

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "version": self.version}

    @classmethod
    def from_dict(cls, d: Any) -> Software:
        d = _object(d)
        return cls(str(d["name"]), str(d["version"]))


@dataclass(frozen=True)
class InputFile:
    """One file a result was computed from, with its sha256: a campaign directory's file
    (``benchd solve``), or a sealed dataset with its id and plate (the daemon)."""

    file: str
    sha256: str
    dataset_id: int | None = None
    plate: str | None = None

    def to_dict(self) -> dict[str, Any]:
        if self.dataset_id is None and self.plate is None:
            return {"file": self.file, "sha256": self.sha256}
        return {"dataset_id": self.dataset_id, "file": self.file, "plate": self.plate,
                "sha256": self.sha256}

    @classmethod
    def from_dict(cls, d: Any) -> InputFile:
        d = _object(d)
        return cls(str(d["file"]), str(d["sha256"]), d.get("dataset_id"), d.get("plate"))


@dataclass(frozen=True)
class RequestedOptions:
    """The solve options a daemon solve was asked for (``POST .../solves``): ``mode`` and
    ``velocity_only`` always, then the others the request set off their default (noise,
    keep_outliers, gravity_sigma_mgal, max_temperature_span_c), in the order stored."""

    mode: str
    velocity_only: bool
    others: tuple[tuple[str, Any], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "velocity_only": self.velocity_only, **dict(self.others)}

    @classmethod
    def from_dict(cls, d: Any) -> RequestedOptions:
        d = _object(d)
        others = tuple((k, v) for k, v in d.items() if k not in ("mode", "velocity_only"))
        return cls(str(d["mode"]), bool(d["velocity_only"]), others)
