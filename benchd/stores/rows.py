"""Typed rows of the daemon's stores: what a store returns, and what the API answers.

Each row is a frozen pydantic model whose field names and ``model_dump(mode="json")`` are
exactly the JSON object the API has always answered for it (the REST contract; the same
models are the FastAPI response models).  Structured columns (site, plates, noise model,
calibration, counts, quality, options, inputs, result, audit detail) stay JSON objects:
their shapes are the campaign.json / benchd-result/1 formats (docs/formats.md), checked
where they are written, not here.

``CampaignRow`` is a row of ``GET /api/campaigns``; ``CampaignDetail`` adds the count of
datasets per state (a single campaign).  ``DatasetRow`` is a row of a dataset list;
``DatasetDetail`` adds its transitions (a single dataset).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict


class Row(BaseModel):
    """Base of the typed rows: frozen (a row is a snapshot of the database), no extra keys."""

    model_config = ConfigDict(frozen=True, extra="forbid")


class ImuRow(Row):
    id: int
    serial: str
    model: str
    created_at: float


class CampaignRow(Row):
    id: int
    imu_id: int
    name: str
    site: dict[str, Any]
    plates: dict[str, Any]
    initial_calibration: dict[str, Any]
    noise: dict[str, Any]
    sample_kind: str
    sample_rate_hz: float
    spec: dict[str, Any]  # the campaign.json document without datasets (extra keys kept)
    created_at: float
    created_by: str
    imu_serial: str
    imu_model: str


class CampaignDetail(CampaignRow):
    dataset_states: dict[str, int]  # state -> number of the campaign's datasets in it


class TransitionRow(Row):
    """One stored protocol transition of a dataset (``seq`` counts from 1 per dataset)."""

    seq: int
    device_t: float | None
    host_t: float
    from_state: str
    to_state: str
    reason: str
    actor: str
    bench_id: str


class DatasetRow(Row):
    id: int
    campaign_id: int
    plate: str
    state: str
    reason: str
    counts: dict[str, Any]
    quality: dict[str, Any]  # quality figures; a static run's kind (benchd.noise_run)
    sample_path: str | None  # absolute (resolved under this daemon's data directory)
    n_samples: int
    checksum: str | None  # sha256 of the sealed sample file
    start_device_t: float | None
    end_device_t: float | None
    created_at: float
    updated_at: float
    sealed_at: float | None
    created_by: str
    bench_id: str
    transition_seq: int  # the seq of its last stored transition (0 while armed): not a column


class DatasetDetail(DatasetRow):
    transitions: list[TransitionRow]


class CampaignWithDatasets(CampaignDetail):
    """A campaign with its datasets (the answer of a campaign zip import)."""

    datasets: list[DatasetRow]


class SolveBrief(Row):
    """A solve as a campaign lists it."""

    id: int
    status: str
    progress: float
    created_at: float


class CampaignView(CampaignWithDatasets):
    """``GET /api/campaigns/{id}``: the campaign, its datasets and its solves in brief."""

    solves: list[SolveBrief]


class SolveRow(Row):
    """A solve as the API shows it (the queue's job document is not a field of it)."""

    id: int
    campaign_id: int
    status: str
    progress: float
    message: str
    options: dict[str, Any]
    # [{"id", "file", "plate", "sha256"}] at submission (rows of release 0.1.0 hold other
    # shapes, e.g. [id, sha256]: kept as stored)
    inputs: list[Any]
    software_version: str
    result: dict[str, Any] | None  # the benchd-result/1 document once done
    error: str | None
    created_at: float
    started_at: float | None
    finished_at: float | None
    created_by: str
    bench_id: str  # the bench that submitted it
    lease_owner: str | None
    lease_until: float | None
    attempts: int


class AuditRow(Row):
    id: int
    at: float
    actor: str
    action: str
    target: str
    detail: dict[str, Any]
    bench_id: str


class SealedFileCheck(Row):
    """The check of one sealed sample file against its stored sha256."""

    id: int
    ok: bool
    problem: str


class Recovery(Row):
    """What crash recovery changed at start-up."""

    datasets: list[DatasetRow]
    solves: list[SolveRow]
