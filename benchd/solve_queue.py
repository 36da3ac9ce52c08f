"""The solve queue: the ``solves`` table itself, claimed with ``SELECT ... FOR UPDATE SKIP
LOCKED`` (PostgreSQL) under a lease, so ``benchd worker`` on any host runs the lab's solves.

A solve is claimable when it has a ``job`` (its input document, written by the daemon that
accepted it) and is ``queued``, or ``running`` with a lease that has expired (its worker died:
SIGKILL, power, network).  The claim, in one transaction, sets ``running``, the worker's
name as ``lease_owner``, ``lease_until`` = database clock + ``lease_s`` (one clock for every
host) and counts the start in ``attempts``.  The worker renews the lease (with the progress)
while the solve runs; every write of the worker, the final one included, is conditional on
``lease_owner`` being itself and the status ``running``: a worker whose lease was taken over
writes nothing, so a solve is completed once, by the one worker holding the lease, whatever
the others did.  A solve started ``max_attempts`` times without finishing fails with that
reason instead of being retried again.  Cancel sets ``cancelled``; the worker sees it at its
next renewal and stops the solve.

Solves are pure functions of their inputs (the worker re-checks every sha256), so running one
again after a dead worker gives the same result.

With SQLite the daemon keeps running its own solves (benchd/jobs.py, today's path); the queue
works on SQLite too (one writer at a time makes the claim atomic), which the unit tests use.
"""

from __future__ import annotations

import os
import socket
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, and_, or_, select, text, update

from benchd import schema as S
from benchd.errors import JobFinished
from benchd.job_protocol import FINAL, JobState, wait_until_final
from benchd.jobs import JobManager, solve_campaign_job
from benchd.solve_spec import SolveSpec
from benchd.storage import NotFound, StateConflict, Storage
from benchd.stores.rows import SolveRow

LEASE_S = 30.0
MAX_ATTEMPTS = 3


def default_worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def db_now(conn: Connection) -> float:
    """The database's clock (unix seconds): the one clock every host's lease is read by."""
    if conn.dialect.name == "postgresql":
        return float(conn.execute(text("SELECT extract(epoch from clock_timestamp())"))
                     .scalar_one())
    return time.time()


@dataclass(frozen=True)
class Claim:
    solve_id: int
    job: dict[str, Any]
    attempt: int


class SolveQueue:
    """Queue operations of one worker (``owner``) on a :class:`Storage`."""

    def __init__(self, storage: Storage, owner: str | None = None, lease_s: float = LEASE_S,
                 max_attempts: int = MAX_ATTEMPTS) -> None:
        if lease_s <= 0:
            raise ValueError(f"lease_s must be > 0, got {lease_s}")
        self.storage, self.lease_s, self.max_attempts = storage, float(lease_s), max_attempts
        self.owner = owner or default_worker_name()

    def enqueue(self, solve_id: int, job: dict[str, Any]) -> None:
        """Make a queued solve claimable with its input document."""
        with self.storage._tx() as conn:
            res = conn.execute(update(S.solves).where(S.solves.c.id == solve_id,
                                                      S.solves.c.status == "queued")
                               .values(job=job))
            if res.rowcount != 1:
                raise StateConflict(f"solve {solve_id} is not queued; cannot enqueue it")

    def claim(self) -> Claim | None:
        """The oldest claimable solve, now leased to this worker; None if there is none."""
        while True:
            with self.storage._tx() as conn:
                now = db_now(conn)
                c = S.solves.c
                q = (select(c.id, c.status, c.attempts, c.job, c.lease_owner)
                     .where(c.job.is_not(None),
                            or_(c.status == "queued",
                                and_(c.status == "running", c.lease_until < now)))
                     .order_by(c.id).limit(1))
                if conn.dialect.name == "postgresql":
                    q = q.with_for_update(skip_locked=True)
                row = conn.execute(q).first()
                if row is None:
                    return None
                sid, status, attempts = int(row.id), row.status, int(row.attempts)
                if attempts >= self.max_attempts:
                    err = (f"solve {sid} was started {attempts} times and its worker stopped "
                           f"each time without finishing (last: {row.lease_owner}); not "
                           "retried again")
                    conn.execute(update(S.solves).where(c.id == sid).values(
                        status="failed", error=err, message="failed", finished_at=now,
                        lease_until=None))
                    self.storage._audit(conn, self.owner, "solve_status", f"solve:{sid}",
                                        {"from": status, "to": "failed", "error": err}, now)
                    continue
                note = ("started" if status == "queued" else
                        f"restarted after the lease of {row.lease_owner} expired")
                conn.execute(update(S.solves).where(c.id == sid).values(
                    status="running", lease_owner=self.owner, lease_until=now + self.lease_s,
                    attempts=attempts + 1, started_at=now, progress=0.0,
                    message=f"{note} on {self.owner}"))
                self.storage._audit(conn, self.owner, "solve_status", f"solve:{sid}",
                                    {"from": status, "to": "running", "worker": self.owner,
                                     "attempt": attempts + 1}, now)
                return Claim(sid, dict(row.job), attempts + 1)

    def _mine(self, solve_id: int) -> Any:
        c = S.solves.c
        return and_(c.id == solve_id, c.lease_owner == self.owner, c.status == "running")

    def renew(self, solve_id: int, progress: float | None = None,
              message: str | None = None) -> bool:
        """Extend the lease (and store the progress); False when the lease is no longer
        this worker's (taken over, or the solve was cancelled): stop the solve then."""
        with self.storage._tx() as conn:
            values: dict[str, Any] = {"lease_until": db_now(conn) + self.lease_s}
            if progress is not None:
                values["progress"] = float(progress)
            if message is not None:
                values["message"] = message
            res = conn.execute(update(S.solves).where(self._mine(solve_id)).values(**values))
            return res.rowcount == 1

    def finish(self, solve_id: int, status: str, result: Any = None,
               error: str | None = None) -> bool:
        """Store the final state, only if this worker still holds the lease; False (and
        nothing written) otherwise."""
        if status not in ("done", "failed"):
            raise ValueError(f"status: {status!r} is not done or failed")
        with self.storage._tx() as conn:
            now = db_now(conn)
            values: dict[str, Any] = {"status": status, "finished_at": now,
                                      "lease_until": None, "message": status}
            if status == "done":
                values.update(result=result, progress=1.0)
            else:
                values["error"] = error
            res = conn.execute(update(S.solves).where(self._mine(solve_id)).values(**values))
            if res.rowcount != 1:
                return False
            self.storage._audit(conn, self.owner, "solve_status", f"solve:{solve_id}",
                                {"from": "running", "to": status, "error": error,
                                 "worker": self.owner}, now)
            return True

    def release(self, solve_id: int) -> bool:
        """Give a running solve back to the queue at once (this worker is stopping)."""
        with self.storage._tx() as conn:
            # A hand-back is not a failed start: it does not count towards max_attempts.
            res = conn.execute(update(S.solves).where(self._mine(solve_id)).values(
                status="queued", lease_owner=None, lease_until=None, progress=0.0,
                attempts=S.solves.c.attempts - 1,
                message=f"released by {self.owner} (stopping)"))
            return res.rowcount == 1

    def cancel(self, solve_id: int, actor: str = "api") -> SolveRow:
        """Cancel a queued or running solve (its worker stops at its next renewal)."""
        with self.storage._tx() as conn:
            c = S.solves.c
            cur = conn.execute(select(c.status).where(c.id == solve_id)).first()
            if cur is None:
                raise NotFound("solve", solve_id)
            now = db_now(conn)
            res = conn.execute(update(S.solves).where(
                c.id == solve_id, c.status.in_(["queued", "running"])).values(
                status="cancelled", finished_at=now, lease_until=None,
                message="cancelled" + (" while running" if cur[0] == "running" else
                                       " before it started")))
            if res.rowcount != 1:
                raise StateConflict(f"solve {solve_id} is {cur[0]}; only queued or running "
                                    "solves can be cancelled")
            self.storage._audit(conn, actor, "solve_status", f"solve:{solve_id}",
                                {"from": cur[0], "to": "cancelled"}, now)
        return self.storage.get_solve(solve_id)


# --- the worker loop ------------------------------------------------------------------------
class Worker:
    """Claims solves and runs each in a child process (benchd/jobs.py's pool, one slot),
    renewing the lease with the progress; ``run()`` until ``stop()``."""

    def __init__(self, queue: SolveQueue, poll_s: float = 1.0,
                 log: Any = None) -> None:
        self.queue, self.poll_s = queue, float(poll_s)
        self._stop = threading.Event()
        self._log = log or (lambda msg: None)
        self._current: Claim | None = None
        self._lost = threading.Event()
        self._jobs = JobManager(1, on_update=self._on_update,
                                progress_interval_s=min(1.0, queue.lease_s / 4))

    def stop(self) -> None:
        self._stop.set()

    def _on_update(self, st: JobState) -> None:
        """Progress from the child: stored with a lease renewal (throttled by the pool)."""
        cl = self._current
        if cl is None or st.status != "running":
            return
        if not self.queue.renew(cl.solve_id, st.progress, st.message):
            self._lost.set()

    def run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    claim = self.queue.claim()
                except Exception:  # the database is away: retry, never die
                    self._log(f"claim failed: {traceback.format_exc(limit=1).strip()}")
                    self._stop.wait(self.poll_s)
                    continue
                if claim is None:
                    self._stop.wait(self.poll_s)
                    continue
                self._run_one(claim)
        finally:
            self._jobs.shutdown()

    def _run_one(self, claim: Claim) -> None:
        self._log(f"solve {claim.solve_id}: attempt {claim.attempt} on {self.queue.owner}")
        jid = f"{claim.solve_id}.{claim.attempt}"
        self._current = claim
        self._lost.clear()
        try:
            self._jobs.submit(jid, solve_campaign_job, SolveSpec.from_json(claim.job))
            while True:
                st = self._jobs.wait(jid, timeout=self.queue.lease_s / 3)
                if st.status in FINAL:
                    break
                if self._stop.is_set():
                    self._jobs.cancel(jid)
                    self.queue.release(claim.solve_id)
                    self._log(f"solve {claim.solve_id}: released (stopping)")
                    return
                lost = self._lost.is_set()
                if not lost:
                    try:  # with the latest progress (the pool throttles its reports)
                        lost = not self.queue.renew(claim.solve_id, st.progress, st.message)
                    except Exception:  # keep solving; the lease may still be renewed
                        self._log(f"renew failed: {traceback.format_exc(limit=1).strip()}")
                if lost:
                    self._jobs.cancel(jid)
                    self._log(f"solve {claim.solve_id}: lease lost or cancelled; stopped")
                    return
            if st.status == "done":
                ok = self.queue.finish(claim.solve_id, "done", result=st.result)
            elif st.status == "failed":
                ok = self.queue.finish(claim.solve_id, "failed", error=st.error)
            else:
                ok = False
            self._log(f"solve {claim.solve_id}: {st.status}"
                      + ("" if ok else " (not stored: the lease was no longer ours)"))
        finally:
            self._current = None


class QueueJobs:
    """The daemon's side on PostgreSQL, in place of :class:`benchd.jobs.JobManager` (both
    are a :class:`benchd.job_protocol.Jobs`): ``submit`` enqueues the solve in the database;
    ``get``/``cancel``/``wait`` read and change its row; with ``run_worker`` the daemon also
    runs a :class:`Worker` thread (a lab with a worker host turns it off).
    ``on_change(row)`` is called for every change of a solve's status or progress seen by a
    0.5 s poll (the page's SSE events)."""

    def __init__(self, storage: Storage, run_worker: bool = True, lease_s: float = LEASE_S,
                 on_change: Any = None, owner: str | None = None) -> None:
        self.storage = storage
        self.queue = SolveQueue(storage, owner or f"{storage.bench_id}@"
                                f"{default_worker_name()}", lease_s)
        self._stop = threading.Event()
        self._on_change = on_change
        self._seen: dict[int, tuple[str, float]] = {}
        self.worker: Worker | None = Worker(self.queue) if run_worker else None
        self._threads = [threading.Thread(target=self._watch, name="benchd-solve-watch",
                                          daemon=True)]
        if self.worker is not None:
            self._threads.append(threading.Thread(target=self.worker.run,
                                                  name="benchd-solve-worker", daemon=True))
        for t in self._threads:
            t.start()

    def submit(self, job_id: str, func: Callable[..., Any], *args: Any) -> JobState:
        """Enqueue ``solve_campaign_job(spec)``: the only job the queue runs."""
        if func is not solve_campaign_job or len(args) != 1 or not isinstance(
                args[0], SolveSpec):
            raise ValueError("the solve queue runs solve_campaign_job only, with one SolveSpec")
        self.queue.enqueue(int(job_id), args[0].to_json())
        return JobState(job_id, "queued", message="queued")

    def get(self, job_id: str) -> JobState | None:
        try:
            s = self.storage.get_solve(int(job_id))
        except NotFound:
            return None
        return JobState(job_id, s.status, s.progress, s.message, s.result, s.error,
                        s.started_at, s.finished_at)

    def cancel(self, job_id: str) -> JobState:
        try:
            self.queue.cancel(int(job_id))
        except StateConflict as err:
            raise JobFinished(str(err)) from None
        st = self.get(job_id)
        assert st is not None
        return st

    def wait(self, job_id: str, timeout: float | None = None) -> JobState:
        return wait_until_final(self.get, job_id, timeout, 0.05)

    def _watch(self) -> None:
        """Every change of an unfinished solve, and every solve finished since the last
        poll (even one never seen unfinished), is passed to ``on_change`` once."""
        since: float | None = None
        while not self._stop.wait(0.5):
            if self._on_change is None:
                continue
            c = S.solves.c
            try:
                with self.storage.engine.connect() as conn:
                    now = db_now(conn)
                    recent = c.finished_at >= (now - 5.0 if since is None else since - 1.0)
                    rows = [dict(r._mapping) for r in conn.execute(
                        select(c.id, c.status, c.progress, c.message, c.error).where(
                            or_(c.status.in_(["queued", "running"]), recent)))]
            except Exception:  # the database is away for a moment: the next poll sees it
                continue
            since = now
            live = set()
            for s in rows:
                live.add(s["id"])
                key = (s["status"], s["progress"])
                if self._seen.get(s["id"]) != key:
                    self._on_change(s)
                    self._seen[s["id"]] = key
            for sid in set(self._seen) - live:  # finished before the overlap: forget it
                del self._seen[sid]

    def shutdown(self) -> None:
        self._stop.set()
        if self.worker is not None:
            self.worker.stop()
        for t in self._threads:
            t.join(timeout=15)
