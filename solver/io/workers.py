"""Worker processes for a solve (``benchd solve --jobs N``): datasets in parallel.

:class:`ProcessPool` is a :class:`solver.dataset_terms.DatasetPool` whose tasks run in N
worker processes; each worker gets the campaign once (forked, or pickled: a streamed
campaign is only its paths) and reads the datasets it is given from their own files, so
every process holds one dataset at a time.  The per-dataset work is the same function as
in one process (:mod:`solver.dataset_terms`), and results come back in dataset order, so
the solve is identical to ``--jobs 1``.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

from solver.campaign import Campaign
from solver.dataset_terms import Task, run_task

T = TypeVar("T")
_CAMPAIGN: Campaign | None = None  # the worker's campaign (set by the initializer)


def _init(campaign: Campaign) -> None:
    global _CAMPAIGN
    _CAMPAIGN = campaign


def _run(task: Task[T], index: int) -> T:
    assert _CAMPAIGN is not None, "worker not initialized"
    return run_task(_CAMPAIGN, task, index)


class ProcessPool:
    """Runs dataset tasks in ``jobs`` worker processes; use as a context manager."""

    def __init__(self, campaign: Campaign, jobs: int, start_method: str | None = None) -> None:
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
        # fork by default: the workers start at once with the solver imported (spawn would
        # import numpy, scipy and the compiled navigation again in every worker); a process
        # that runs other threads (a server, a test session) should pass "forkserver".
        if start_method is None:
            start_method = "fork" if "fork" in multiprocessing.get_all_start_methods() else None
        ctx = multiprocessing.get_context(start_method)
        self.jobs = jobs
        self._ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init,
                                       initargs=(campaign,))

    def map(self, task: Task[T], indices: Sequence[int]) -> Iterator[T]:
        indices = list(indices)
        return self._ex.map(_run, [task] * len(indices), indices)

    def map_calls(self, fn: Callable[[int], T], indices: Sequence[int]) -> Iterator[T]:
        """``fn(index)`` in the worker processes, results in order; ``fn`` must pickle (a
        module-level function, or a functools.partial of one).  E.g. a streamed campaign's
        first, checked read of each dataset (:func:`solver.io.stream.first_read`), run in a
        short-lived pool before the solve: the CSV parser (pyarrow, ~45 MB of resident
        memory once imported) then never loads in the solve's own processes."""
        return self._ex.map(fn, list(indices))

    def close(self) -> None:
        self._ex.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
