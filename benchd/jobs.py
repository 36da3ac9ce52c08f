"""Solve jobs off the event loop: a small pool of worker processes.

Each job runs in its own process (forkserver start method: the daemon has threads, so plain
fork is unsafe), at most ``workers`` at once, the rest queued.  The worker reports through a
one-way multiprocessing pipe: ``("progress", fraction, message)`` from the solver's progress
callback, then ``("done", result)`` or ``("failed", message)``.  Cancel removes a queued job
or terminates the running process (a solve has no side effects to undo: only the parent
stores results).  A monitor thread owns the processes and calls ``on_update(state)`` on every
change; that callback stores the state and publishes it.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from multiprocessing.connection import Connection, wait
from typing import Any

from benchd.errors import JobExists, JobFinished, JobsShutDown, UnknownJob
from benchd.guards import holdpoint
from benchd.job_protocol import FINAL, STATUSES, Jobs, JobState, wait_until_final
from benchd.solve_spec import SolveSpec

__all__ = ["FINAL", "STATUSES", "JobManager", "JobState", "Jobs", "solve_campaign_job"]


@dataclass
class _Job:
    state: JobState
    func: Callable[..., Any]
    args: tuple
    proc: Any = None
    conn: Connection | None = None
    cancel_requested: bool = False
    last_progress_emit: float = field(default=0.0)


def _exit_with_pool(pool_pid: int, poll_s: float = 0.5) -> None:
    """End this worker process when the pool's process is gone (SIGKILLed daemon or
    `benchd worker`; the forkserver in between outlives it, so the parent is no sign).  A
    solve can compute for minutes between two progress reports; nobody would read it."""

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            try:
                os.kill(pool_pid, 0)
            except (ProcessLookupError, PermissionError):  # gone (or the pid reused)
                os._exit(1)

    threading.Thread(target=watch, name="benchd-pool-watch", daemon=True).start()


def _run_in_worker(conn: Connection, func: Callable[..., Any], args: tuple,
                   pool_pid: int | None = None) -> None:
    """Worker process entry: ``func(*args, progress=cb)``; report over ``conn``."""
    if pool_pid is not None:
        _exit_with_pool(pool_pid)

    def progress(fraction: float, message: str = "") -> None:
        conn.send(("progress", float(fraction), str(message)))
        if fraction > 0:
            holdpoint("solve_progress")

    try:
        result = func(*args, progress=progress)
    except BaseException as exc:  # the parent must learn every failure, with its reason
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        conn.send(("failed", detail, traceback.format_exc()))
    else:
        conn.send(("done", result))
    finally:
        conn.close()


def _context() -> mp.context.BaseContext:
    try:
        return mp.get_context("forkserver")
    except ValueError:  # platforms without forkserver
        return mp.get_context("spawn")


class JobManager:
    """Process-pool job runner with progress, cancel and a final state per job (a
    :class:`benchd.job_protocol.Jobs`)."""

    def __init__(
        self,
        workers: int = 1,
        on_update: Callable[[JobState], None] | None = None,
        progress_interval_s: float = 0.2,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self._on_update = on_update or (lambda s: None)
        self._progress_interval = progress_interval_s
        self._ctx = _context()
        self._jobs: dict[str, _Job] = {}
        self._queue: deque[str] = deque()
        self._lock = threading.RLock()
        self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
        self._stop = False
        self._thread = threading.Thread(target=self._monitor, name="benchd-jobs", daemon=True)
        self._thread.start()

    # --- public ---------------------------------------------------------------------------
    def submit(self, job_id: str, func: Callable[..., Any], *args: Any) -> JobState:
        """Queue ``func(*args, progress=cb)`` (module-level, picklable) under ``job_id``."""
        with self._lock:
            if self._stop:
                raise JobsShutDown("job manager is shut down")
            if job_id in self._jobs:
                raise JobExists(f"job {job_id!r} exists")
            job = _Job(JobState(job_id, "queued", message="queued"), func, args)
            self._jobs[job_id] = job
            self._queue.append(job_id)
        self._emit(job.state)
        self._poke()
        return job.state

    def get(self, job_id: str) -> JobState | None:
        with self._lock:
            job = self._jobs.get(job_id)
            return job.state if job else None

    def cancel(self, job_id: str) -> JobState:
        """Cancel a queued or running job; a finished job raises ValueError naming its status."""
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                raise UnknownJob(job_id)
            st = job.state.status
            if st in FINAL:
                raise JobFinished(
                    f"job {job_id} is {st}; only queued or running jobs can be cancelled"
                )
            if st == "queued":
                self._queue.remove(job_id)
                self._finish(job, "cancelled", message="cancelled before it started")
                return job.state
            job.cancel_requested = True
            proc = job.proc
        if proc is not None:
            proc.terminate()
        self._poke()
        # The monitor reaps the process and finalizes the state; wait briefly for it.
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            with self._lock:
                if job.state.status in FINAL:
                    return job.state
            time.sleep(0.01)
        return job.state

    def wait(self, job_id: str, timeout: float | None = None) -> JobState:
        return wait_until_final(self.get, job_id, timeout, 0.02)

    def shutdown(self) -> None:
        """Terminate running workers, cancel queued jobs, stop the monitor."""
        with self._lock:
            self._stop = True
            for jid in list(self._queue):
                self._finish(self._jobs[jid], "cancelled", message="daemon stopped")
            self._queue.clear()
            procs = [j.proc for j in self._jobs.values() if j.proc is not None]
            for j in self._jobs.values():
                if j.state.status == "running":
                    j.cancel_requested = True
        for p in procs:
            if p.is_alive():
                p.terminate()
        self._poke()
        self._thread.join(timeout=10)
        for p in procs:
            p.join(timeout=5)

    # --- internals ------------------------------------------------------------------------
    def _poke(self) -> None:
        try:
            self._wake_w.send(None)
        except OSError:
            pass

    def _emit(self, state: JobState) -> None:
        try:
            self._on_update(state)
        except Exception:  # a failing listener must not kill the monitor
            traceback.print_exc()

    def _finish(self, job: _Job, status: str, **changes: Any) -> None:
        job.state = replace(job.state, status=status, finished=time.time(), **changes)
        if status == "done":
            job.state = replace(job.state, progress=1.0)
        self._emit(job.state)

    def _start_queued(self) -> None:
        with self._lock:
            running = sum(1 for j in self._jobs.values() if j.state.status == "running")
            while self._queue and running < self.workers and not self._stop:
                job = self._jobs[self._queue.popleft()]
                r, w = self._ctx.Pipe(duplex=False)
                proc = self._ctx.Process(  # type: ignore[attr-defined]
                    target=_run_in_worker, args=(w, job.func, job.args, os.getpid()),
                    daemon=True
                )
                try:
                    proc.start()
                except Exception as exc:  # e.g. an unpicklable job: the job fails, not us
                    r.close()
                    w.close()
                    self._finish(job, "failed", error=f"cannot start worker: {exc}",
                                 message="failed")
                    continue
                w.close()  # the child holds the only writer: EOF tells us it is gone
                job.proc, job.conn = proc, r
                job.state = replace(
                    job.state, status="running", started=time.time(), message="started"
                )
                running += 1
                self._emit(job.state)

    def _monitor(self) -> None:
        while True:
            self._start_queued()
            with self._lock:
                conns = {j.conn: j for j in self._jobs.values() if j.conn is not None}
                if self._stop and not conns:
                    return
            ready = wait([self._wake_r, *conns], timeout=0.5)
            for c in ready:
                if c is self._wake_r:
                    try:
                        while self._wake_r.poll():
                            self._wake_r.recv()
                    except (EOFError, OSError):
                        pass
                    continue
                self._handle(conns[c])  # type: ignore[index]  # one of the job pipes

    def _handle(self, job: _Job) -> None:
        assert job.conn is not None
        try:
            msg = job.conn.recv()
        except (EOFError, OSError):
            msg = None
        with self._lock:
            if msg is None:  # the worker is gone without a final word
                job.conn.close()
                job.conn = None
                job.proc.join(timeout=5)
                if job.state.status == "running":
                    if job.cancel_requested:
                        self._finish(job, "cancelled", message="cancelled while running")
                    else:
                        code = job.proc.exitcode
                        self._finish(
                            job, "failed", error=f"worker process exited with code {code}",
                            message="failed",
                        )
                return
            tag = msg[0]
            if tag == "progress" and job.state.status == "running":
                job.state = replace(job.state, progress=msg[1], message=msg[2])
                now = time.monotonic()
                if now - job.last_progress_emit >= self._progress_interval:
                    job.last_progress_emit = now
                    self._emit(job.state)
            elif tag == "done":
                self._finish(job, "done", result=msg[1], message="done")
            elif tag == "failed":
                self._finish(job, "failed", error=msg[1], message="failed")


# --- the solve job ------------------------------------------------------------------------
def solve_campaign_job(spec: SolveSpec, progress: Callable[[float, str], None]) -> dict:
    """Worker side of a solve: verify every input file against its recorded sha256, build the
    solver campaign from the sealed sample files, solve, return the result document.

    ``spec``: the campaign.json fields (no datasets), the sealed dataset files (id, file,
    plate, path, sha256), the options and the software (:class:`benchd.solve_spec.SolveSpec`).
    """
    from benchd.samplefile import file_sha256
    from benchd.sealed_datasets import SealedDatasets
    from solver.estimator import solve
    from solver.io.campaign_header import CampaignHeader
    from solver.io.result import result_to_dict
    from solver.result_sections import InputFile, RequestedOptions, Software

    entries = spec.datasets
    if not entries:
        raise ValueError("the campaign has no complete datasets to solve")
    progress(0.0, f"checking {len(entries)} dataset files")
    for d in entries:
        digest = file_sha256(d.path)
        if digest != d.sha256:
            raise ValueError(
                f"dataset {d.id} ({d.path}): sha256 {digest} differs from the sealed "
                f"checksum {d.sha256}; the file changed after it was sealed"
            )
    header = CampaignHeader.from_spec(spec.campaign, "campaign")
    for i, d in enumerate(entries):
        header.plate(d.plate, f"campaign.datasets[{i}]")
    # Read when the solve visits each dataset: one in memory at a time (issue 15).
    campaign = header.campaign(SealedDatasets([asdict(d) for d in entries]))
    opts = spec.options
    result = solve(campaign, opts.solver_options(), progress)
    # What the daemon knows and the solve does not: the sealed inputs, the options asked
    # for and the software the solve was submitted with.
    result = replace(
        result,
        inputs=tuple(InputFile(d.file, d.sha256, d.id, d.plate) for d in entries),
        options=RequestedOptions.from_dict(opts.to_dict()),
        software=Software.from_dict(spec.software),
    )
    return result_to_dict(result)
