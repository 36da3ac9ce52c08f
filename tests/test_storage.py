"""Storage on SQLite and on a real PostgreSQL server (conftest_pg): every test that takes the
``store`` fixture runs on both backends; test_storage_postgres.py has PostgreSQL's own."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from helpers.storage_inputs import spec
from sqlalchemy import select

from benchd import schema as S
from benchd.protocol import Action, DatasetProtocol, Stillness, Transition
from benchd.samplefile import SampleWriter, file_sha256
from benchd.storage import (
    SQLITE_NAME,
    InvalidInput,
    NotFound,
    NotYourBench,
    StateConflict,
    Storage,
    normalize_url,
    resolve_url,
)
from drivers.frames import empty_samples

# The storage layer on SQLite and on the real PostgreSQL server (conftest.py; docs/lab.md):
# every test that takes ``store`` runs once per backend.
BACKENDS = ("sqlite", "postgresql")


@pytest.fixture
def store(tmp_path, db_url):
    if db_url is None:
        s = Storage(data_dir=tmp_path / "var")
    else:
        s = Storage(url=db_url)
        assert s.dialect == "postgresql" and s.url.startswith("postgresql+psycopg://")
    yield s
    s.close()


def run_protocol(store: Storage, ds_id: int, plate: str = "level") -> DatasetProtocol:
    """Drive one dataset through the whole protocol, storing every transition."""
    p = DatasetProtocol(plate)
    events = [Stillness(0.0, True, 1.0), Action("locked", "ann")]
    events += [Stillness(float(t), True, 1.0 + t) for t in range(1, 6)]
    events += [Action("unlocked", "ann"), Stillness(6.0, False), Stillness(30.0, True, 1.0),
               Action("locked", "ann"), Stillness(35.0, True, 6.0)]
    for i, ev in enumerate(events):
        for tr in p.handle(ev, 1000.0 + i):
            if tr.to_state == "complete":
                store.seal_dataset(ds_id, "ab" * 32, 3501, transition=tr,
                                   counts=p.counts, quality={"rest_s": 5.0})
            else:
                store.record_transition(ds_id, tr)
    return p


def test_campaign_create_list_get(store):
    c = store.create_campaign(spec(), actor="ann", now=10.0)
    assert c.imu_serial == "SN-1" and c.imu_model == "FOG-Q"
    assert c.sample_kind == "rate" and c.sample_rate_hz == 100.0
    assert set(c.plates) == {"level", "side"} and c.name == "first campaign"
    assert c.spec["operator_note"] == "extra keys are kept"
    assert c.spec["format"] == "benchd-campaign/1" and "datasets" not in c.spec
    assert c.created_at == 10.0 and c.dataset_states == {}
    c2 = store.create_campaign(spec(), actor="ann")
    assert c2.imu_id == c.imu_id  # same IMU serial, one IMU row
    assert [x.id for x in store.list_campaigns()] == [c.id, c2.id]
    assert len(store.list_imus()) == 1
    assert store.get_campaign(c.id).initial_calibration == spec()["initial_calibration"]
    with pytest.raises(NotFound, match="campaign 999 not found"):
        store.get_campaign(999)


@pytest.mark.parametrize(
    "mutate,match",
    [
        (lambda d: d.pop("site"), r"campaign\.site: missing"),
        (lambda d: d.update(sample_kind="pulses"), r"campaign\.sample_kind"),
        (lambda d: d.update(sample_rate_hz=-1), r"campaign\.sample_rate_hz: must be > 0"),
        (lambda d: d.update(plates={}), r"campaign\.plates"),
        (lambda d: d["initial_calibration"].pop("gyro"), r"initial_calibration\.gyro"),
        (lambda d: d.update(name=5), r"campaign\.name"),
    ],
)
def test_campaign_bad_fields_are_named(store, mutate, match):
    d = spec()
    mutate(d)
    with pytest.raises(InvalidInput, match=match):
        store.create_campaign(d)
    assert store.list_campaigns() == []


def test_dataset_lifecycle_transitions_and_audit(store):
    c = store.create_campaign(spec())
    ds = store.create_dataset(c.id, "level", actor="ann")
    assert ds.state == "armed" and ds.transitions == [] and ds.checksum is None
    p = run_protocol(store, ds.id)
    got = store.get_dataset(ds.id)
    assert got.state == "complete" and got.checksum == "ab" * 32
    assert got.n_samples == 3501 and got.quality == {"rest_s": 5.0}
    assert got.reason == p.reason and got.sealed_at is not None
    assert got.start_device_t == 0.0 and got.end_device_t == 35.0
    stored = [Transition(**{k: getattr(t, k) for k in (
        "device_t", "host_t", "from_state", "to_state", "reason", "actor")})
        for t in got.transitions]
    assert stored == p.transitions
    assert [t.seq for t in got.transitions] == list(range(1, 6))
    assert store.get_campaign(c.id).dataset_states == {"complete": 1}
    actions = [a.action for a in store.list_audit(target=f"dataset:{ds.id}")]
    assert actions.count("transition") == 5 and "seal_dataset" in actions
    assert "create_dataset" in actions


def test_dataset_bad_inputs_change_nothing(store):
    c = store.create_campaign(spec())
    with pytest.raises(InvalidInput, match=r"unknown plate 'nose'.*\['level', 'side'\]"):
        store.create_dataset(c.id, "nose")
    with pytest.raises(NotFound):
        store.create_dataset(12345, "level")
    ds = store.create_dataset(c.id, "level")
    wrong = Transition(1.0, 2.0, "ready", "motion", "unlocked", "ann")
    with pytest.raises(StateConflict, match="stored state is 'armed'"):
        store.record_transition(ds.id, wrong)
    with pytest.raises(StateConflict, match="only a dataset in a final state"):
        store.seal_dataset(ds.id, "00" * 32, 0)
    with pytest.raises(InvalidInput, match="sha256"):
        store.seal_dataset(ds.id, "nothex", 0)
    with pytest.raises(InvalidInput, match="state: 'flying'"):
        store.update_dataset_state(ds.id, "flying")
    after = store.get_dataset(ds.id)
    assert after.state == "armed" and after.transitions == []
    with pytest.raises(NotFound, match="dataset 999"):
        store.get_dataset(999)
    store.update_dataset_state(ds.id, "aborted", reason="by test")
    with pytest.raises(StateConflict, match="final"):
        store.update_dataset_state(ds.id, "armed")
    store.seal_dataset(ds.id, "00" * 32, 0)
    with pytest.raises(StateConflict, match="already sealed"):
        store.seal_dataset(ds.id, "00" * 32, 0)


def test_solves(store):
    c = store.create_campaign(spec())
    inputs = [{"dataset_id": 1, "sha256": "ab" * 32}]
    sv = store.create_solve(c.id, {"mode": "gauss-newton"}, inputs, "0.1.0", actor="ann")
    assert sv.status == "queued" and sv.progress == 0.0 and sv.inputs == inputs
    store.update_solve(sv.id, status="running", started_at=5.0)
    store.update_solve(sv.id, progress=0.5, message="iteration 1")
    result = {"parameters": [1.0, 2.5e-6], "chi2_dof": 0.93, "notes": ["all observable"]}
    done = store.update_solve(sv.id, status="done", progress=1.0, result=result,
                              finished_at=9.0)
    assert done.result == result and done.status == "done" and done.progress == 1.0
    assert [s.id for s in store.list_solves(c.id)] == [sv.id]
    with pytest.raises(InvalidInput, match="solve.status"):
        store.update_solve(sv.id, status="finished")
    with pytest.raises(InvalidInput, match="unknown fields"):
        store.update_solve(sv.id, colour="red")
    with pytest.raises(NotFound):
        store.update_solve(999, status="done")
    with pytest.raises(NotFound):
        store.create_solve(999, {}, [], "0.1.0")
    audits = [a.detail for a in store.list_audit(target=f"solve:{sv.id}")
              if a.action == "solve_status"]
    assert [(a["from"], a["to"]) for a in reversed(audits)] == [("queued", "running"),
                                                              ("running", "done")]


def write_samples(path: Path, n: int) -> str:
    rec = empty_samples(n)
    rec["seq"] = np.arange(n)
    rec["gyro"][:, 0] = np.arange(n)
    w = SampleWriter(path, {"sample_kind": "rate", "sample_rate_hz": 100.0})
    w.append(rec)
    return w.seal().sha256


def test_recover_after_crash(store, tmp_path):
    c = store.create_campaign(spec())
    sealed = store.create_dataset(c.id, "level")
    sealed_path = tmp_path / "sealed.samples"
    store.set_sample_path(sealed.id, str(sealed_path))
    write_samples(sealed_path, 3501)
    run_protocol(store, sealed.id)
    store.update_dataset_state(sealed.id, "complete")  # no-op on the state
    armed = store.create_dataset(c.id, "side")
    moving = store.create_dataset(c.id, "level")
    mpath = tmp_path / "moving.samples"
    store.set_sample_path(moving.id, str(mpath))
    p = DatasetProtocol("level")
    for tr in p.handle(Action("locked"), 1.0):
        store.record_transition(moving.id, tr)
    w = SampleWriter(mpath, {"sample_kind": "rate", "sample_rate_hz": 100.0})
    w.append(empty_samples(250))
    with open(mpath, "ab") as fh:  # the crash tore the last record
        fh.write(b"\x01" * 40)
    running = store.create_solve(c.id, {}, [], "0.1.0")
    store.update_solve(running.id, status="running")

    out = store.recover_after_crash(now=77.0)
    assert sorted(d.id for d in out.datasets) == sorted([armed.id, moving.id])
    m = store.get_dataset(moving.id)
    assert m.state == "interrupted" and m.n_samples == 250
    assert "while plate_start" in m.reason and "250 samples kept" in m.reason
    assert "torn last record of 40 bytes" in m.reason
    assert m.checksum == file_sha256(mpath)
    assert m.transitions[-1].actor == "recovery"
    a = store.get_dataset(armed.id)
    assert a.state == "interrupted" and "no samples" in a.reason
    assert store.get_dataset(sealed.id).state == "complete"
    sv = store.get_solve(running.id)
    assert sv.status == "failed" and "restarted" in sv.error
    # idempotent
    assert store.recover_after_crash().model_dump() == {"datasets": [], "solves": []}
    w.close()


def test_benches_sharing_a_database_own_their_datasets(store, tmp_path):
    """Two daemons on one database (bench ids "bench-1" and "bench-2"): campaigns and solves
    are lab-wide, each dataset is changed and recovered only by the bench that recorded it,
    and every row names its bench."""
    other = Storage(store.url, data_dir=tmp_path / "bench2", bench_id="bench-2")
    try:
        c = store.create_campaign(spec())
        assert [x.id for x in other.list_campaigns()] == [c.id]  # lab-wide
        mine = store.create_dataset(c.id, "level", actor="ann")
        theirs = other.create_dataset(c.id, "side", actor="bob")
        assert (mine.bench_id, theirs.bench_id) == ("bench-1", "bench-2")
        # bench 1 never touches bench 2's active dataset, whatever the call
        p = DatasetProtocol("side")
        tr = p.handle(Action("locked"), 1.0)[0]
        for change in (lambda: store.record_transition(theirs.id, tr),
                       lambda: store.update_dataset_state(theirs.id, "aborted"),
                       lambda: store.set_sample_path(theirs.id, str(tmp_path / "x")),
                       lambda: store.settle_dataset(theirs.id, "interrupted", "x", None,
                                                    None, 0)):
            with pytest.raises(NotYourBench, match="recorded by bench 'bench-2'"):
                change()
        assert other.get_dataset(theirs.id).state == "armed"
        other.record_transition(theirs.id, tr)  # its own bench may
        sv = other.create_solve(c.id, {}, [], "0.1.0")
        assert sv.bench_id == "bench-2" and store.get_solve(sv.id).status == "queued"
        # bench 1 restarts after a crash: only its own dataset and solves are recovered
        out = store.recover_after_crash(now=5.0)
        assert [d.id for d in out.datasets] == [mine.id] and out.solves == []
        assert other.get_dataset(theirs.id).state == tr.to_state
        assert store.get_solve(sv.id).status == "queued"
        out = other.recover_after_crash(now=6.0)
        assert [d.id for d in out.datasets] == [theirs.id]
        assert [s.id for s in out.solves] == [sv.id]
        t = other.get_dataset(theirs.id).transitions
        assert {x.bench_id for x in t} == {"bench-2"} and t[-1].actor == "recovery"
        assert {d.id: d.bench_id for d in store.list_datasets(bench_id="bench-2")} == {
            theirs.id: "bench-2"}
        audit = {(a.target, a.action): a.bench_id for a in store.list_audit(500)}
        assert audit[(f"dataset:{mine.id}", "create_dataset")] == "bench-1"
        assert audit[(f"dataset:{theirs.id}", "create_dataset")] == "bench-2"
        assert audit[(f"campaign:{c.id}", "create_campaign")] == "bench-1"
    finally:
        other.close()


def test_verify_sealed_detects_corruption(store, tmp_path):
    c = store.create_campaign(spec())
    ds = store.create_dataset(c.id, "level")
    path = tmp_path / "a.samples"
    sha = write_samples(path, 100)
    store.set_sample_path(ds.id, str(path))
    store.update_dataset_state(ds.id, "complete")
    store.seal_dataset(ds.id, sha, 100)
    assert [v.model_dump() for v in store.verify_sealed()] == [
        {"id": ds.id, "ok": True, "problem": ""}]
    data = bytearray(path.read_bytes())
    data[-5] ^= 0xFF
    path.write_bytes(bytes(data))
    [res] = store.verify_sealed(c.id)
    assert not res.ok and "does not match" in res.problem
    path.unlink()
    assert "missing" in store.verify_sealed()[0].problem


def test_concurrent_threads(store):
    c = store.create_campaign(spec())
    errors: list[BaseException] = []

    def worker(k: int) -> None:
        try:
            for _ in range(5):
                ds = store.create_dataset(c.id, "level", actor=f"t{k}")
                run_protocol(store, ds.id)
        except BaseException as err:  # reported below
            errors.append(err)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    states = [d.state for d in store.list_datasets(c.id)]
    assert states == ["complete"] * 30
    with store.engine.connect() as conn:
        n = len(conn.execute(select(S.transitions.c.id)).all())
    assert n == 30 * 5


def test_reopen_keeps_everything(tmp_path):
    s = Storage(data_dir=tmp_path)
    c = s.create_campaign(spec())
    ds = s.create_dataset(c.id, "level")
    run_protocol(s, ds.id)
    s.close()
    s2 = Storage(data_dir=tmp_path)
    assert s2.get_dataset(ds.id).state == "complete"
    assert s2.url.startswith("sqlite:///") and (tmp_path / "benchd.sqlite").exists()
    assert SQLITE_NAME == "benchd.sqlite"  # the daemon's file, one name everywhere
    with s2.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
    s2.close()


def test_urls(monkeypatch, tmp_path):
    assert normalize_url("postgresql://u@h/db") == "postgresql+psycopg://u@h/db"
    assert normalize_url("postgres://u@h:5/db") == "postgresql+psycopg://u@h:5/db"
    assert normalize_url("postgresql+psycopg://u@h/db") == "postgresql+psycopg://u@h/db"
    assert normalize_url("sqlite:///x.db") == "sqlite:///x.db"
    monkeypatch.setenv("BENCHD_DATABASE_URL", "postgresql://lab/benchd")
    assert resolve_url(None, tmp_path) == "postgresql+psycopg://lab/benchd"
    monkeypatch.delenv("BENCHD_DATABASE_URL")
    assert resolve_url(None, tmp_path) == f"sqlite:///{tmp_path / SQLITE_NAME}"


def test_typed_rows_are_the_tables_columns_and_dump_as_stored(store):
    """The typed rows (benchd.stores.rows, the API's response models) have exactly the
    columns of their tables, and their JSON is the stored row's."""
    import json

    from benchd.stores import rows as R

    def cols(t, drop=()):
        return {c.name for c in t.c} - set(drop)

    assert set(R.ImuRow.model_fields) == cols(S.imus)
    assert set(R.CampaignRow.model_fields) == cols(S.campaigns) | {"imu_serial", "imu_model"}
    # transition_seq: the seq of the last stored transition, read with the row
    assert set(R.DatasetRow.model_fields) == cols(S.datasets) | {"transition_seq"}
    assert set(R.TransitionRow.model_fields) == cols(S.transitions, ("id", "dataset_id"))
    assert set(R.SolveRow.model_fields) == cols(S.solves, ("job",))
    assert set(R.AuditRow.model_fields) == cols(S.audit)
    c = store.create_campaign(spec())
    ds = store.create_dataset(c.id, "level")
    run_protocol(store, ds.id)
    sv = store.create_solve(c.id, {"mode": "paper"}, [{"id": ds.id}], "0.1.0")
    store.update_solve(sv.id, status="done", result={"chi2_dof": 1.25, "notes": ["a"]})
    with store.engine.connect() as conn:
        raw = {t.name: [dict(r._mapping) for r in conn.execute(select(t).order_by(t.c.id))]
               for t in (S.datasets, S.solves, S.audit)}
    [d] = raw["datasets"]
    d["transition_seq"] = max(t.seq for t in store.get_dataset(ds.id).transitions)
    [s] = raw["solves"]
    s.pop("job")
    same = [(store.get_dataset(ds.id, with_transitions=False), d),
            (store.get_solve(sv.id), s)]
    same += list(zip(reversed(store.list_audit(1000)), raw["audit"], strict=True))
    for row, stored in same:
        assert row.model_dump(mode="json") == json.loads(json.dumps(stored))
