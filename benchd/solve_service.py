"""Starting a solve: from a campaign id and the request's options to a stored, queued solve
and the :class:`benchd.solve_spec.SolveSpec` its job runs (the router only translates HTTP).

A solve is tied to its exact inputs: the ids and sha256 checksums of the campaign's complete
datasets at submission time (static noise runs are not calibration datasets), the options
and the software version, stored with the solve; the job re-verifies every checksum before
it reads a file.
"""

from __future__ import annotations

from dataclasses import dataclass

from benchd.certificate import software_version
from benchd.job_protocol import Jobs
from benchd.names import dataset_name
from benchd.noise_run import is_static
from benchd.solve_spec import SolveChoices, SolveInput, SolveSpec
from benchd.storage import StateConflict, Storage
from benchd.stores.rows import DatasetRow


class NothingToSolve(StateConflict):
    """The campaign has no complete calibration dataset (409)."""


@dataclass(frozen=True)
class StartedSolve:
    solve_id: int
    spec: SolveSpec


def dataset_file_name(d: DatasetRow) -> str:
    return f"{dataset_name(d.id)}.csv"


def solve_spec(storage: Storage, campaign_id: int, choices: SolveChoices) -> SolveSpec:
    """The spec of a solve of the campaign's complete datasets now (NotFound for an unknown
    campaign, NothingToSolve when none is complete)."""
    camp = storage.get_campaign(campaign_id)
    complete = [d for d in storage.list_datasets(campaign_id)
                if d.state == "complete" and not is_static(d)]
    if not complete:
        raise NothingToSolve(
            f"campaign {campaign_id} has no complete datasets to solve; record some first")
    entries = []
    for d in complete:
        assert d.sample_path is not None and d.checksum is not None  # complete = sealed
        entries.append(SolveInput(d.id, dataset_file_name(d), d.plate, d.sample_path,
                                  d.checksum))
    return SolveSpec(campaign=camp.spec, datasets=tuple(entries), options=choices,
                     software=software_version())


def start_solve(storage: Storage, jobs: Jobs, campaign_id: int, choices: SolveChoices,
                actor: str) -> StartedSolve:
    """Store a queued solve of the campaign and submit its job."""
    from benchd.jobs import solve_campaign_job

    spec = solve_spec(storage, campaign_id, choices)
    solve_id = storage.create_solve(
        campaign_id, options=choices.to_dict(), inputs=spec.inputs,
        software_version=spec.software["version"], actor=actor,
    ).id
    jobs.submit(str(solve_id), solve_campaign_job, spec)
    return StartedSolve(solve_id, spec)
