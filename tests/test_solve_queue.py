"""The solve queue on the solves table (benchd/solve_queue.py), on SQLite and on a real
PostgreSQL server: claim under a lease, renewal, a taken-over lease writes nothing, so a solve
completes once; attempts are bounded; cancel; SKIP LOCKED lets two workers claim side by side.
Lease expiry is injected (lease_until moved into the past), never waited for."""

from __future__ import annotations

import pytest
from helpers.storage_inputs import spec
from sqlalchemy import select, text, update

from benchd import schema as S
from benchd.solve_queue import QueueJobs, SolveQueue
from benchd.storage import StateConflict, Storage

# make_client's apps here run on the real PostgreSQL server (conftest.py): the queue's daemon
BACKENDS = ("postgresql",)


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    url = (f"sqlite:///{tmp_path / 'q.sqlite'}" if request.param == "sqlite"
           else request.getfixturevalue("pg_url"))
    s = Storage(url, data_dir=tmp_path)
    yield s
    s.close()


def _queued(store: Storage, n: int = 1) -> list[int]:
    c = store.create_campaign(spec())
    ids = []
    for _ in range(n):
        sid = store.create_solve(c.id, {"mode": "gauss-newton"}, [], "0.1.0").id
        SolveQueue(store).enqueue(sid, {"job": sid})
        ids.append(sid)
    return ids


def _expire(store: Storage, sid: int) -> None:
    """The holder's lease runs out (as after SIGKILL), without waiting for it."""
    with store.engine.begin() as conn:
        conn.execute(update(S.solves).where(S.solves.c.id == sid).values(lease_until=0.0))


def _done_audits(store: Storage, sid: int) -> list[dict]:
    return [a for a in store.list_audit(1000, target=f"solve:{sid}")
            if a.action == "solve_status" and a.detail["to"] == "done"]


def test_a_taken_over_lease_writes_nothing_and_the_solve_completes_once(store) -> None:
    (sid,) = _queued(store)
    a, b = SolveQueue(store, "worker-a", lease_s=60), SolveQueue(store, "worker-b", lease_s=60)
    got = a.claim()
    assert got is not None and (got.solve_id, got.job, got.attempt) == (sid, {"job": sid}, 1)
    row = store.get_solve(sid)
    assert row.status == "running" and row.lease_owner == "worker-a"
    assert row.attempts == 1 and "job" not in row.model_dump()  # the worker's, not the API's
    assert b.claim() is None  # the lease holds
    assert a.renew(sid, 0.4, "fitting") and store.get_solve(sid).progress == 0.4
    _expire(store, sid)  # worker a is gone (or stalled) past its lease
    again = b.claim()
    assert again is not None and again.solve_id == sid and again.attempt == 2
    assert "restarted after the lease of worker-a expired" in store.get_solve(sid).message
    # worker a comes back: every write of it is refused, its result is never stored
    assert not a.renew(sid, 0.9)
    assert not a.finish(sid, "done", result={"by": "a"})
    assert not a.finish(sid, "failed", error="late")
    assert b.finish(sid, "done", result={"by": "b"})
    assert not b.finish(sid, "done", result={"by": "b twice"})
    row = store.get_solve(sid)
    assert (row.status, row.result, row.progress) == ("done", {"by": "b"}, 1.0)
    assert row.attempts == 2 and row.lease_until is None
    assert [x.detail["worker"] for x in _done_audits(store, sid)] == ["worker-b"]
    assert a.claim() is None and b.claim() is None  # done is never claimed again


def test_a_solve_whose_worker_keeps_dying_fails_after_max_attempts(store) -> None:
    (sid,) = _queued(store)
    q = SolveQueue(store, "w", lease_s=60, max_attempts=3)
    for attempt in (1, 2, 3):
        got = q.claim()
        assert got is not None and got.attempt == attempt
        _expire(store, sid)
    assert q.claim() is None
    row = store.get_solve(sid)
    assert row.status == "failed" and "started 3 times" in row.error
    assert row.error.endswith("not retried again")


def test_cancel_queued_and_running(store) -> None:
    s1, s2 = _queued(store, 2)
    q = SolveQueue(store, "w", lease_s=60)
    assert q.cancel(s2).status == "cancelled"
    got = q.claim()
    assert got is not None and got.solve_id == s1
    assert q.cancel(s1).message == "cancelled while running"
    assert not q.renew(s1) and not q.finish(s1, "done", result={})
    assert store.get_solve(s1).status == "cancelled"
    with pytest.raises(StateConflict, match="is cancelled"):
        q.cancel(s1)
    assert q.claim() is None


def test_a_stopping_worker_hands_its_solve_back_at_once(store) -> None:
    """SIGTERM: the worker releases the solve; the next worker takes it without waiting for
    the lease, and the hand-back is not counted as a failed start."""
    (sid,) = _queued(store)
    a, b = SolveQueue(store, "a", lease_s=600), SolveQueue(store, "b", lease_s=600)
    assert a.claim() is not None and b.claim() is None
    assert a.release(sid) and not a.release(sid)
    row = store.get_solve(sid)
    assert (row.status, row.lease_owner, row.attempts) == ("queued", None, 0)
    got = b.claim()
    assert got is not None and got.attempt == 1 and not a.renew(sid)


def test_a_solve_without_its_job_is_not_claimed(store) -> None:
    c = store.create_campaign(spec())
    sid = store.create_solve(c.id, {}, [], "0.1.0").id
    assert SolveQueue(store).claim() is None
    jobs = QueueJobs(store, run_worker=False)
    try:
        assert jobs.get(str(sid)).status == "queued"
        with pytest.raises(ValueError, match="runs solve_campaign_job only"):
            jobs.submit(str(sid), print, {})
    finally:
        jobs.shutdown()


def test_skip_locked_two_workers_claim_side_by_side(pg_url, tmp_path) -> None:
    store = Storage(pg_url, data_dir=tmp_path)
    try:
        s1, s2 = _queued(store, 2)
        other = store.engine.connect()
        tx = other.begin()
        try:  # another worker is in the middle of claiming solve 1: its row is locked
            other.execute(select(S.solves.c.id).where(S.solves.c.id == s1).with_for_update())
            other.execute(text("SET LOCAL lock_timeout = '30s'"))
            got = SolveQueue(store, "w2").claim()  # does not wait for the lock
            assert got is not None and got.solve_id == s2
        finally:
            tx.rollback()
            other.close()
        got = SolveQueue(store, "w1").claim()
        assert got is not None and got.solve_id == s1
    finally:
        store.close()


def test_the_daemon_runs_queued_solves_itself_on_postgresql(make_client) -> None:
    """solve_worker = "daemon" (the default): a daemon on PostgreSQL queues the solve in the
    database and its own queue worker runs it; a second solve is cancelled while queued or
    running; the API shows the lease."""
    from helpers.files import small_campaign_zip
    from helpers.rest_flow import AUTH, TOKEN
    from helpers.waits import wait_for

    c = make_client(token=TOKEN, sim_rate_hz=100.0)
    assert c.app.state.storage.dialect == "postgresql"
    hub, events = c.app.state.hub, []
    publish = hub.publish

    def spy(cls, payload=None):
        if cls == "solve":
            events.append(dict(payload))
        return publish(cls, payload)

    hub.publish = spy  # the page's SSE "solve" events, from the queue's watcher
    r = c.post("/api/campaigns/import", headers=AUTH,
               files={"file": ("c.zip", small_campaign_zip(), "application/zip")})
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    sid = c.post(f"/api/campaigns/{cid}/solves", json={}, headers=AUTH).json()["id"]
    other = c.post(f"/api/campaigns/{cid}/solves", json={}, headers=AUTH).json()["id"]
    r = c.post(f"/api/solves/{other}/cancel", headers=AUTH)
    assert r.status_code == 200 and r.json()["status"] == "cancelled", r.text
    assert c.post(f"/api/solves/{other}/cancel", headers=AUTH).status_code == 409
    done = wait_for(lambda: (lambda j: j if j["status"] in ("done", "failed") else None)(
        c.get(f"/api/solves/{sid}").json()), 300, 0.2)
    assert done["status"] == "done", done["error"]
    assert done["attempts"] == 1 and done["lease_owner"].startswith("bench-1@")
    assert done["result"]["inputs"] and "job" not in done
    assert c.get(f"/api/solves/{other}").json()["status"] == "cancelled"
    wait_for(lambda: any(e["id"] == sid and e["status"] == "done" for e in events), 30)
    mine = [e["status"] for e in events if e["id"] == sid]
    assert mine.count("done") == 1 and mine[-1] == "done", mine


def test_benchd_worker_refuses_sqlite_and_a_schema_behind(pg_url, tmp_path, capsys) -> None:
    from helpers.old_release_db import old_release_database

    from benchd.cli import main
    from benchd.storage import normalize_url

    assert main(["worker", "--database-url", f"sqlite:///{tmp_path / 'x.sqlite'}"]) == 2
    assert "needs the lab's PostgreSQL database" in capsys.readouterr().err
    old_release_database(normalize_url(pg_url))
    assert main(["worker", "--database-url", pg_url]) == 1
    err = capsys.readouterr().err
    assert "`benchd db upgrade`" in err and "release 0.1.0" in err
