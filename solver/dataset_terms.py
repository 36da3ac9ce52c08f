"""One dataset -> its share of the solve, so a solve holds one dataset at a time.

The estimator (:mod:`solver.estimator`) needs from each dataset only small arrays: in a
first *scan* its rest-window noise blocks, rest cuts and temperature conditions; in every
Gauss-Newton pass its end errors, measurements, 6x30 sensitivity, plate sensitivity and
(first pass) 6x6 noise covariance.  :func:`scan_dataset` and :func:`dataset_terms` compute
these from one :class:`~solver.campaign.Dataset`; a :class:`DatasetPool` runs a task over
the datasets of a campaign, one dataset at a time (:class:`SerialPool`, here) or in worker
processes that each read their own dataset files (:mod:`solver.io.workers`).

A campaign's ``datasets`` may be any sequence that loads a dataset when indexed (e.g. the
streaming reader of :mod:`solver.io.campaign`); such a sequence offers ``names`` and
``plates`` so that labels need no loading (:func:`labels`).  Pure: no files, clocks or
threads here.

Extension point: a new per-dataset quantity (e.g. more sensitivity columns) is computed in
:func:`dataset_terms` and carried in :class:`DatasetTerms`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

from solver.bias_noise import with_bias_noise
from solver.campaign import Campaign, Dataset, NoiseModel
from solver.earth import Site
from solver.model import Calibration
from solver.plates import Plate
from solver.rests import RestBlocks, rest_blocks, rest_windows
from solver.result_sections import DatasetTemperature
from solver.rotation import log_so3
from solver.sensitivity import linearize
from solver.strapdown import navigate, prepare
from solver.temperature import dataset_conditions

T = TypeVar("T")
# A task: (dataset index, dataset, its plate, site) -> a small picklable result.
Task = Callable[[int, Dataset, Plate, Site], T]


def labels(datasets: Sequence[Dataset]) -> tuple[list[str], list[str]]:
    """(names, plate names) of a campaign's datasets, without loading a streamed sequence."""
    names, plates = getattr(datasets, "names", None), getattr(datasets, "plates", None)
    if names is not None and plates is not None:
        return list(names), list(plates)
    return [ds.name for ds in datasets], [ds.plate for ds in datasets]


class DatasetPool(Protocol):
    """Runs a task over some datasets of a campaign; results in the order of ``indices``."""

    def map(self, task: Task[T], indices: Sequence[int]) -> Iterator[T]: ...


class SerialPool:
    """One dataset at a time in this process (each loaded when its turn comes)."""

    def __init__(self, campaign: Campaign) -> None:
        self.campaign = campaign

    def map(self, task: Task[T], indices: Sequence[int]) -> Iterator[T]:
        return (run_task(self.campaign, task, i) for i in indices)


def run_task(campaign: Campaign, task: Task[T], index: int) -> T:
    ds = campaign.datasets[index]
    return task(index, ds, campaign.plate_of(ds), campaign.site)


# --- the scan ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class DatasetScan:
    """What a solve keeps of a dataset between passes (besides its name and plate)."""

    n: int
    duration: float
    rest: RestBlocks  # the rest-window noise blocks (solver.rests)
    rest_cuts: tuple[int, int] | None  # rows ending the start rest / starting the end rest
    rest_times: tuple[float, float] | None  # their durations from the start, s
    conditions: DatasetTemperature | None  # solver.temperature.dataset_conditions


def rest_cuts(ds: Dataset, wins: list[slice] | None = None) -> tuple[int, int] | None:
    """Rows ending at the end of the start rest and at the start of the end rest."""
    wins = rest_windows(ds) if wins is None else wins
    if len(wins) != 2:
        return None
    n_s = wins[0].stop
    n_r = wins[1].start + (0 if ds.sample_kind == "increment" else 1)
    if n_s < 8 or n_r - n_s < 8:
        return None
    return n_s, n_r


def head(ds: Dataset, n_rows: int) -> Dataset:
    """The first ``n_rows`` samples of a dataset (the same timing rules)."""
    return Dataset(ds.name, ds.plate, ds.sample_kind, ds.rate_hz, ds.gyro[:n_rows],
                   ds.accel[:n_rows])


def scan_dataset(index: int, ds: Dataset, plate: Plate, site: Site) -> DatasetScan:
    """The first pass over a dataset (a :data:`Task`)."""
    wins = rest_windows(ds)
    cuts = rest_cuts(ds, wins)
    times = None if cuts is None else tuple(head(ds, k).duration for k in cuts)
    return DatasetScan(ds.n, ds.duration, rest_blocks(ds, wins), cuts, times,  # type: ignore[arg-type]
                       dataset_conditions(ds))


# --- one Gauss-Newton pass --------------------------------------------------------------------
@dataclass(frozen=True)
class TermsRequest:
    """What one pass asks of every dataset.  ``mode``: "full" (attitude and velocity),
    "end" (end velocity) or "rests" (velocity at both rests and at the end);
    ``covariance``: the datasets whose noise covariance is wanted (the first pass)."""

    cal: np.ndarray  # (30,)
    jacobian: bool
    covariance: frozenset[int]
    mode: str
    noise: NoiseModel
    cuts: tuple[tuple[int, int] | None, ...] = ()  # per dataset, for mode "rests"

    def __call__(self, index: int, ds: Dataset, plate: Plate, site: Site) -> DatasetTerms:
        return dataset_terms(ds, plate.C_nb, site, Calibration(self.cal), self.noise,
                             self.jacobian, index in self.covariance, self.mode,
                             self.cuts[index] if self.mode == "rests" else None)


@dataclass(frozen=True)
class DatasetTerms:
    """One dataset's contribution at one calibration."""

    E: np.ndarray  # (6,) end errors [psi; v]
    Y: np.ndarray  # (k,) the measurements the solve uses
    J: np.ndarray | None  # (6, 30) sensitivity of E
    P: np.ndarray | None  # (6, 3) plate-offset sensitivity of E (same offset at both locks)
    JY: np.ndarray | None  # (k, 30)
    PY: np.ndarray | None  # (k, 3)
    covariance: np.ndarray | None  # (6, 6) of E (white and bias noise, plate), if asked


SEL = {"full": slice(0, 6), "end": slice(3, 6)}


def dataset_terms(ds: Dataset, C_plate: np.ndarray, site: Site, cal: Calibration,
                  noise: NoiseModel, jacobian: bool, covariance: bool, mode: str,
                  cuts: tuple[int, int] | None = None) -> DatasetTerms:
    """Navigate one dataset from its plate with ``cal`` and linearize it there."""
    prep = prepare(ds, site)
    nav = navigate(ds, cal, C_plate, site, prepared=prep)
    E = np.concatenate([log_so3(nav.C_end @ C_plate.T), nav.v_end])
    J = P = cov = None
    want_cov = covariance and mode != "rests"  # the rests' covariance is closed-form
    if jacobian:
        lin = linearize(prep, cal, nav, noise, covariance=want_cov)
        J, P = lin.jacobian, lin.plate
        if want_cov:
            cov = with_bias_noise(lin.covariance, lin.jacobian, nav.A, ds.duration, site, noise)
    del nav, prep
    if mode != "rests":
        sel = SEL[mode]
        return DatasetTerms(E, E[sel], J, P, None if J is None else J[sel],
                            None if P is None else P[sel], cov)
    if cuts is None:
        raise ValueError(f"{ds.name}: the rests mode needs the dataset's rest cuts")
    Y = np.empty(9)
    JY = np.empty((9, 30)) if jacobian else None
    PY = np.empty((9, 3)) if jacobian else None
    for q, n_rows in enumerate(cuts):
        part = head(ds, n_rows)
        prep_q = prepare(part, site)
        nav_q = navigate(part, cal, C_plate, site, prepared=prep_q)
        Y[3 * q:3 * q + 3] = nav_q.v_end
        if JY is not None and PY is not None:
            lq = linearize(prep_q, cal, nav_q, None)
            JY[3 * q:3 * q + 3] = lq.jacobian[3:]
            PY[3 * q:3 * q + 3] = lq.plate[3:]
    Y[6:] = E[3:]
    if JY is not None and PY is not None and J is not None and P is not None:
        JY[6:], PY[6:] = J[3:], P[3:]
    return DatasetTerms(E, Y, J, P, JY, PY, cov)
