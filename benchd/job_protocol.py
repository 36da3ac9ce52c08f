"""The interface of a job runner, shared by the daemon's process pool
(:class:`benchd.jobs.JobManager`) and the lab's PostgreSQL queue
(:class:`benchd.solve_queue.QueueJobs`): a job's state, the calls, and the one wait loop.

A job is identified by a string (a solve's id); its state goes ``queued -> running ->
done | failed | cancelled``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from benchd.errors import UnknownJob

STATUSES = ("queued", "running", "done", "failed", "cancelled")
FINAL = ("done", "failed", "cancelled")


@dataclass(frozen=True)
class JobState:
    id: str
    status: str
    progress: float = 0.0
    message: str = ""
    result: Any = None
    error: str | None = None
    started: float | None = None
    finished: float | None = None


class Jobs(Protocol):
    """What the API and the worker ask of a job runner."""

    def submit(self, job_id: str, func: Callable[..., Any], *args: Any) -> JobState:
        """Queue ``func(*args, progress=cb)`` under ``job_id`` (JobExists if it exists)."""
        ...

    def get(self, job_id: str) -> JobState | None:
        """The job's state; None for an unknown job."""
        ...

    def cancel(self, job_id: str) -> JobState:
        """Cancel a queued or running job (JobFinished when it has already finished)."""
        ...

    def wait(self, job_id: str, timeout: float | None = None) -> JobState:
        """The job's state once final, or as it is when ``timeout`` seconds have passed."""
        ...

    def shutdown(self) -> None:
        ...


def wait_until_final(get: Callable[[str], JobState | None], job_id: str,
                     timeout: float | None, poll_s: float) -> JobState:
    """Poll ``get(job_id)`` every ``poll_s`` until the state is final or ``timeout`` has
    passed (UnknownJob for a job ``get`` does not know)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        st = get(job_id)
        if st is None:
            raise UnknownJob(job_id)
        if st.status in FINAL or (deadline is not None and time.monotonic() > deadline):
            return st
        time.sleep(poll_s)
