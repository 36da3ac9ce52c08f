"""Response models of the bench's status and of the computed reports: health, device,
bench configuration, a campaign's plan checklist, a static run's noise report, a comparison
of two solves.  The same field names and shapes as the JSON the API has always answered
(resources: :mod:`benchd.api.schemas`)."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

from pydantic import ConfigDict, Field, create_model

from benchd.api.schemas import Number, Out
from benchd.protocol import ProtocolConfig


# --- health ---------------------------------------------------------------------------------
class BadSeal(Out):
    id: int
    ok: bool
    problem: str


class SealStatus(Out):
    """The background check of every sealed sample file against its sha256."""

    state: str = Field(description="idle, running, done or failed")
    checked: int
    bad: list[BadSeal] = Field(description="the first 20 files that do not match")
    n_bad: int
    error: str | None
    finished_at: float | None


class Software(Out):
    name: str
    version: str


class Health(Out):
    status: str = Field(description="'ok' or 'degraded' (then 'problems' says why)")
    problems: list[str]
    seals: SealStatus
    software: Software
    uptime_s: float
    device_connected: bool
    simulated: bool
    database: str = Field(description="sqlite or postgresql")
    active_dataset: int | None


# --- device ---------------------------------------------------------------------------------
class Stillness(Out):
    t: float
    still: bool
    still_for: float
    gyro_norm: float
    accel_norm: float
    gyro_spread: float
    accel_spread: float


class LastSample(Out):
    t_device: float
    gyro: list[float]
    accel: list[float]
    temperature: float


class DiskStatus(Out):
    free_bytes: int | None
    total_bytes: int | None
    dataset_bytes: int = Field(description="the most one dataset can take")
    low: bool
    message: str | None


class DeviceStatus(Out):
    url: str | None
    simulated: bool
    connected: bool
    error: str | None
    rate_hz: float | None
    measured_rate_hz: float | None
    drift_ppm: float | None
    drift_flag: bool | None
    sample_kind: str | None
    samples: int
    counters: dict[str, int] = Field(description="the driver's counters (frames, gaps, ...)")
    ring_lost: dict[str, int] = Field(description="samples each ring reader lost")
    stillness: Stillness | None
    last_sample: LastSample | None
    thread_errors: int
    storage_errors: int
    storage: DiskStatus
    can: dict[str, int] | None = Field(description="a CAN link's message counters, else null")


# --- bench configuration --------------------------------------------------------------------
def _limits_model() -> Any:
    """Every field of the protocol's limits (:class:`benchd.protocol.ProtocolConfig`)."""
    hints = typing.get_type_hints(ProtocolConfig)
    fields: dict[str, Any] = {f.name: (hints[f.name], ...)
                              for f in dataclasses.fields(ProtocolConfig)}
    return create_model("ProtocolLimits", __base__=Out, **fields)


ProtocolLimits = _limits_model()


class ConfigDevice(Out):
    url: str | None
    simulated: bool | None
    connected: bool | None
    rate_hz: float | None
    sample_kind: str | None
    imu_serial: str | None


class LabIdentity(Out):
    name: str
    address: str
    accreditation: str


class BenchConfig(Out):
    limits: ProtocolLimits  # type: ignore[valid-type]
    device: ConfigDevice
    campaign_template: dict[str, Any] = Field(
        description="campaign.json fields filled from the device (for the simulated IMU: "
        "serial, site, plates, noise)")
    lab: LabIdentity


# --- a campaign's plan ----------------------------------------------------------------------
class PlanPhase(Out):
    kind: str = Field(description="move or hold")
    t0_s: Number
    duration_s: Number
    words: str


class PlanAttempt(Out):
    dataset_id: int
    state: str | None
    reason: str


class PlanItem(Out):
    index: int
    name: str
    plate: str
    status: str = Field(description="done, active or open")
    words: str
    rest_start_s: Number
    rest_end_s: Number
    motion_s: Number
    phases: list[PlanPhase]
    attempts: list[PlanAttempt]


class PlanChecklist(Out):
    name: str
    n: int
    done: int
    active: int | None
    next: int | None
    items: list[PlanItem]
    plan: dict[str, Any] = Field(description="the benchd-plan/1 document")


# --- a static run's noise report ------------------------------------------------------------
class NoiseReport(Out):
    """The ``benchd-noise/1`` document (docs/formats.md) of a static run."""

    model_config = ConfigDict(extra="allow")  # a document format: kept reports stay whole
    format: str
    source: str
    sample_kind: str
    sample_rate_hz: float
    n_samples: int
    duration_s: float
    confidence: float
    gyro: dict[str, list[float | None]]
    accel: dict[str, list[float | None]]
    intervals: dict[str, Any]
    upper_bounds: dict[str, list[float | None]]
    removed_mean: dict[str, list[float]]
    allan: dict[str, Any] = Field(description="the Allan deviation curves and their fits")
    warnings: list[str]
    dataset_id: int
    sha256: str | None


# --- comparison of two solves ---------------------------------------------------------------
class ParameterChange(Out):
    name: str
    unit: str
    a: float | None
    b: float | None
    change: float | None
    sigma_joint: float | None
    z: float | None
    flagged: bool
    words: str


class ComparedSolve(Out):
    solve_id: int
    campaign_id: int
    label: str


class Comparison(Out):
    since: str
    until: str
    flag_sigma: float
    changes: list[ParameterChange]
    flagged: list[str]
    a: ComparedSolve
    b: ComparedSolve
