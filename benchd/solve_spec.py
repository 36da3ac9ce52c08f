"""What a daemon solve runs: the campaign document, the sealed dataset files with their
checksums, the solve options and the software, as one frozen value.

The same :class:`SolveSpec` goes to either job runner (benchd/jobs.py's process pool, or the
PostgreSQL queue of benchd/solve_queue.py, which stores it as its JSON job document) and is
what :func:`benchd.jobs.solve_campaign_job` reads.  :mod:`benchd.solve_service` builds it
from a campaign id and the request's options.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

MODES = ("gauss-newton", "paper")
NOISE_SOURCES = ("measured", "declared")


@dataclass(frozen=True)
class SolveChoices:
    """The options of a solve, as ``benchd solve`` has them (solver/cli/solve.py): mode,
    ``--velocity-only``, ``--noise``, ``--keep-outliers``, ``--gravity-sigma-mgal``,
    ``--max-temperature-span`` (None: the solver's default)."""

    mode: str = "gauss-newton"
    velocity_only: bool = False
    noise: str = "measured"
    keep_outliers: bool = False
    gravity_sigma_mgal: float = 5.0
    max_temperature_span_c: float | None = None

    # Always written: the options every stored solve and result file has had.
    ALWAYS = ("mode", "velocity_only")

    def to_dict(self) -> dict[str, Any]:
        """The options as stored with the solve and in its result file: ``mode`` and
        ``velocity_only`` always, the others only when they differ from their default (a
        solve with today's defaults stores exactly what it always stored)."""
        defaults = SolveChoices()
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name in self.ALWAYS or getattr(self, f.name) != getattr(defaults, f.name)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SolveChoices:
        """The inverse of :meth:`to_dict` (absent keys take their defaults)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})

    def solver_options(self) -> Any:
        """The solver's :class:`solver.estimator.SolveOptions` for these choices."""
        from solver.estimator import SolveOptions

        opts = SolveOptions(mode=self.mode, velocity_only=self.velocity_only,
                            noise=self.noise, keep_outliers=self.keep_outliers,
                            assumed_gravity_sigma_mgal=self.gravity_sigma_mgal)
        if self.max_temperature_span_c is None:
            return opts
        return dataclasses.replace(opts, max_temperature_span_c=self.max_temperature_span_c)


@dataclass(frozen=True)
class SolveInput:
    """One sealed dataset of a solve: its id, its CSV name in the campaign, its plate, the
    sample file and the sha256 it was sealed with."""

    id: int
    file: str
    plate: str
    path: str
    sha256: str

    def recorded(self) -> dict[str, Any]:
        """What the solve row keeps of it (``inputs``): no path (the file is the bench's)."""
        return {"id": self.id, "file": self.file, "plate": self.plate, "sha256": self.sha256}


@dataclass(frozen=True)
class SolveSpec:
    campaign: Mapping[str, Any]  # campaign.json fields without datasets
    datasets: tuple[SolveInput, ...]
    options: SolveChoices = field(default_factory=SolveChoices)
    software: Mapping[str, Any] = field(default_factory=dict)

    @property
    def inputs(self) -> list[dict[str, Any]]:
        """The inputs stored with the solve: ids, names, plates and checksums."""
        return [d.recorded() for d in self.datasets]

    def to_json(self) -> dict[str, Any]:
        """The queue's job document (JSON)."""
        return {"campaign": dict(self.campaign),
                "datasets": [asdict(d) for d in self.datasets],
                "options": self.options.to_dict(), "software": dict(self.software)}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> SolveSpec:
        """A job document of :meth:`to_json` (also those written before this class)."""
        return cls(campaign=dict(doc["campaign"]),
                   datasets=tuple(SolveInput(int(d["id"]), str(d["file"]), str(d["plate"]),
                                             str(d["path"]), str(d["sha256"]))
                                  for d in doc["datasets"]),
                   options=SolveChoices.from_dict(doc.get("options") or {}),
                   software=dict(doc.get("software") or {}))
