"""Response models of the resources (campaigns, datasets, solves, certificates, tokens,
IMUs): the fields and shapes of the JSON the API has always answered, so that a client
generated from ``/openapi.json`` knows them.

The stored rows are :mod:`benchd.stores.rows` (one model per table); the views here extend
them with what a route adds (a dataset's ``live`` protocol snapshot and next action, a
campaign's datasets and solves, a list row's ``name``).  Every model forbids unknown keys:
a field a handler starts to return without declaring it fails the tests, it is not dropped
from the answer.  Status, bench and report answers: :mod:`benchd.api.schemas_status`.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema, create_model

from benchd.stores.rows import (
    CampaignDetail,
    CampaignRow,
    CampaignView,
    CampaignWithDatasets,
    DatasetDetail,
    DatasetRow,
    SolveBrief,
    SolveRow,
)

__all__ = [
    "CampaignDetail", "CampaignRow", "CampaignView", "CampaignWithDatasets", "CertificateBrief",
    "CertificateRow", "CertificateVerification", "DatasetSummary", "DatasetView",
    "ImuCalibration", "ImuCalibrations", "ImuSummary", "LiveProtocol", "Number", "Out",
    "ParameterValue", "SolveBrief", "SolveCancelled", "SolveInput", "SolveOptions",
    "SolveRow", "SolveStarted", "SolveSummary", "TokenCreated", "TokenRow",
]


# A JSON number passed through as it is (an integer stays an integer): for values the API
# echoes from stored documents (a result's parameters, a plan's durations).
Number = Annotated[int | float, WithJsonSchema({"type": "number"})]


class Out(BaseModel):
    """Base of the response models: unknown keys are an error, not silently dropped."""

    model_config = ConfigDict(extra="forbid")


# --- datasets -------------------------------------------------------------------------------
class LiveProtocol(Out):
    """The protocol's snapshot while the dataset is the bench's active one."""

    kind: str = Field(description="'plate' (plate-to-plate) or 'static' (noise run)")
    duration_s: float | None = Field(description="a static run's set length, device seconds")
    plate: str
    state: str
    reason: str
    next_action: str = Field(description="what the technician does next, in words")
    allowed_actions: list[str]
    recording: bool
    device_t: float | None = Field(description="device time of the last processed sample, s")
    still: bool
    rest_elapsed_s: float
    rest_remaining_s: float | None = Field(description="countdown of the current rest")
    motion_seen: bool
    t_record_start: float | None
    t_unlocked: float | None
    t_locked_end: float | None
    t_end: float | None
    counts: dict[str, int] = Field(description="gaps, crc_errors, invalid, bus_errors")
    transition_seq: int = Field(description="the dataset's transition count (docs/api.md)")


class DatasetView(DatasetDetail):
    """``GET /api/datasets/{id}``, and the answer of arm and of every action."""

    kind: str = Field(description="'plate' or 'static'")
    live: LiveProtocol | None = Field(
        None, description="present while the dataset is the bench's active one")
    next_action: str
    allowed_actions: list[str]
    stored: bool | None = Field(
        None, description="present (false) when the final state is decided but not yet in "
        "the database (the storage is being retried)")
    storage_error: str | None = Field(None, description="present with 'stored'")


def _without(model: type[BaseModel], title: str, drop: tuple[str, ...],
             add: dict[str, Any], doc: str | None = None) -> Any:
    """``model``'s fields less ``drop``, plus ``add`` (a list row shows less than the row)."""
    fields: dict[str, Any] = {n: (f.annotation, f) for n, f in model.model_fields.items()
                              if n not in drop}
    return create_model(title, __base__=Out, __doc__=doc or model.__doc__, **fields, **add)


# A row of ``GET /api/datasets``: the dataset without its file path, with its name.
DatasetSummary = _without(DatasetRow, "DatasetSummary", ("sample_path",), {
    "name": (str, Field(description="the dataset's one name, ds0037"))})


# --- campaigns ------------------------------------------------------------------------------
# --- solves ---------------------------------------------------------------------------------
class SolveOptions(Out):
    """The options a solve was started with: ``mode`` and ``velocity_only`` always, the
    others only when the request set them off their default (docs/api.md)."""

    mode: str = Field(description="'gauss-newton' or 'paper'")
    velocity_only: bool
    noise: str | None = Field(None, description="'measured' or 'declared'")
    keep_outliers: bool | None = None
    gravity_sigma_mgal: float | None = None
    max_temperature_span_c: float | None = None


class SolveInput(Out):
    """One input dataset of a solve, fixed at submission."""

    id: int
    file: str
    plate: str
    sha256: str


class SolveStarted(Out):
    id: int
    status: str
    url: str
    inputs: list[SolveInput]
    options: SolveOptions


class SolveCancelled(Out):
    id: int
    status: str
    message: str


class NamedSolveInput(SolveInput):
    name: str = Field(description="the dataset's one name, ds0037")


class CertificateBrief(Out):
    id: int
    number: str
    status: str
    valid: bool


# A row of ``GET /api/solves``: the solve without its result body, inputs as stored and
# queue bookkeeping, with its named inputs, the verdict and its certificates.
SolveSummary = _without(
    SolveRow, "SolveSummary",
    ("inputs", "result", "bench_id", "lease_owner", "lease_until", "attempts"), {
        "n_inputs": (int, ...),
        "inputs": (list[NamedSolveInput], ...),
        "verdict": (str | None, Field(
            description="'ok', 'warn' or 'fail' once done, else null")),
        "reasons": (list[str], ...),
        "converged": (bool | None, Field(None, description="present once done")),
        "chi2_dof": (float | None, Field(None, description="present once done")),
        "iterations": (int | None, Field(None, description="present once done")),
        "certificates": (list[CertificateBrief] | None, None),
    }, doc="A row of ``GET /api/solves``: a solve without its result body, with the verdict.")


# --- certificates ---------------------------------------------------------------------------
class CertificateRow(Out):
    """A certificate of the register (its HTML is a route of its own)."""

    id: int
    number: str
    solve_id: int
    campaign_id: int
    status: str = Field(description="draft, reviewed, issued or superseded")
    valid: bool
    verdict: str
    reasons: list[str]
    supersedes_id: int | None
    superseded_by_id: int | None
    created_at: float
    created_by: str
    reviewed_at: float | None
    reviewed_by: str | None
    issued_at: float | None
    issued_by: str | None
    sha256: str | None = Field(description="of the frozen HTML, once issued")


class CertificateVerification(CertificateRow):
    verified: bool
    message: str


# --- tokens ---------------------------------------------------------------------------------
class TokenRow(Out):
    """A person's token (never the token itself, nor its hash)."""

    id: int
    name: str
    roles: list[str]
    created_at: float
    created_by: str
    revoked_at: float | None
    revoked_by: str | None
    active: bool


class TokenCreated(TokenRow):
    token: str = Field(description="shown this once; only its argon2 hash is kept")
    note: str


# --- IMUs -----------------------------------------------------------------------------------
class ImuSummary(Out):
    serial: str
    model: str
    created_at: float
    campaigns: int
    calibrations: int = Field(description="issued certificates")
    last_issued_at: float | None


class ParameterValue(Out):
    name: str
    unit: str | None
    estimate: Number | None
    sigma: Number | None
    determined: bool | None


class ImuCalibration(Out):
    id: int
    number: str
    status: str = Field(description="issued or superseded")
    valid: bool
    verdict: str
    issued_at: float | None
    issued_by: str | None
    reviewed_by: str | None
    superseded_by_id: int | None
    solve_id: int
    campaign_id: int
    campaign_name: str
    finished_at: float | None
    day: str = Field(description="the day it was issued, ISO date (UTC)")
    parameters: list[ParameterValue]


class ImuCalibrations(Out):
    serial: str
    model: str
    calibrations: list[ImuCalibration]
