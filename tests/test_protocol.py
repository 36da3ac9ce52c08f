"""Protocol state machine: every (state, event) pair of the table, every rule's reason."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchd.protocol import (
    ACTIONS,
    EVENT_NAMES,
    STATES,
    TRANSITIONS,
    Action,
    DaemonStop,
    DatasetProtocol,
    DeviceLost,
    Faults,
    NotAllowed,
    ProtocolConfig,
    Stillness,
    Tick,
)

NA = "NotAllowed"

# Written out independently of the module's table: what each canonical event does in each state.
EXPECTED: dict[str, dict[str, str]] = {
    "armed": {
        "locked": "plate_start", "unlocked": NA, "abort": "aborted", "still": "armed",
        "moving": "armed", "faults": "armed", "device_lost": "interrupted",
        "daemon_stop": "interrupted", "tick": "armed",
    },
    "plate_start": {
        "locked": NA, "unlocked": NA, "abort": "aborted", "still": "plate_start",
        "moving": "plate_start", "faults": "rejected", "device_lost": "interrupted",
        "daemon_stop": "interrupted", "tick": "plate_start",
    },
    "ready": {
        "locked": NA, "unlocked": "motion", "abort": "aborted", "still": "ready",
        "moving": "rejected", "faults": "rejected", "device_lost": "interrupted",
        "daemon_stop": "interrupted", "tick": "ready",
    },
    "motion": {
        "locked": "plate_stop", "unlocked": NA, "abort": "aborted", "still": "motion",
        "moving": "motion", "faults": "rejected", "device_lost": "interrupted",
        "daemon_stop": "interrupted", "tick": "motion",
    },
    "plate_stop": {
        "locked": NA, "unlocked": NA, "abort": "aborted", "still": "plate_stop",
        "moving": "plate_stop", "faults": "rejected", "device_lost": "interrupted",
        "daemon_stop": "interrupted", "tick": "plate_stop",
    },
}
for _row in EXPECTED.values():
    _row["stop"] = NA  # "stop" ends static runs only
# A static noise run (dataset kind "static"), at rest since "locked".
EXPECTED["static"] = {
    "locked": NA, "unlocked": NA, "abort": "aborted", "stop": "complete", "still": "static",
    "moving": "rejected", "faults": "rejected", "device_lost": "interrupted",
    "daemon_stop": "interrupted", "tick": "static",
}
for _end in ("complete", "aborted", "rejected", "interrupted"):
    EXPECTED[_end] = {k: NA for k in EVENT_NAMES}


def drive(to_state: str, config: ProtocolConfig | None = None) -> DatasetProtocol:
    """A protocol brought to ``to_state`` along the normal path (device time in seconds)."""
    h = 1000.0
    if to_state == "static":
        p = DatasetProtocol("B", config, dataset_kind="static")
        p.handle(Stillness(0.0, True, 3.0), h)
        p.handle(Action("locked", "tester"), h)
        p.handle(Stillness(1.0, True, 4.0), h)
        return p
    p = DatasetProtocol("B", config)
    if to_state == "armed":
        return p
    if to_state in ("aborted", "interrupted"):
        p.handle(Action("abort", "tester") if to_state == "aborted" else DeviceLost(0.0), h)
        return p
    p.handle(Stillness(0.0, True, 3.0), h)
    p.handle(Action("locked", "tester"), h)
    if to_state == "plate_start":
        return p
    if to_state == "rejected":
        p.handle(Faults(0.5, gaps=1), h)
        return p
    for t in (1.0, 2.0, 3.0, 4.0, 5.0):
        p.handle(Stillness(t, True, 3.0 + t), h)
    assert p.state == "ready"
    if to_state == "ready":
        return p
    p.handle(Action("unlocked", "tester"), h)
    p.handle(Stillness(6.0, False), h)
    p.handle(Stillness(12.0, True, 0.5), h)
    if to_state == "motion":
        return p
    p.handle(Action("locked", "tester"), h)
    if to_state == "plate_stop":
        return p
    p.handle(Stillness(17.0, True, 5.5), h)
    assert p.state == "complete"
    return p


def canonical(name: str, p: DatasetProtocol):
    t = (p.device_t or 0.0) + 0.1
    return {
        "locked": Action("locked", "tester"),
        "unlocked": Action("unlocked", "tester"),
        "abort": Action("abort", "tester"),
        "stop": Action("stop", "tester"),
        "still": Stillness(t, True, 0.05),
        "moving": Stillness(t, False),
        "faults": Faults(t, gaps=1),
        "device_lost": DeviceLost(t),
        "daemon_stop": DaemonStop(t),
        "tick": Tick(t),
    }[name]


def test_table_matches_expected_pairs():
    allowed = {(s, k) for s in EXPECTED for k, v in EXPECTED[s].items() if v != NA}
    assert set(TRANSITIONS) == allowed
    assert set(EXPECTED) == set(STATES)


@pytest.mark.parametrize("state,name", list(itertools.product(STATES, EVENT_NAMES)))
def test_every_state_event_pair(state, name):
    p = drive(state)
    assert p.state == state
    before = p.snapshot()
    ev = canonical(name, p)
    want = EXPECTED[state][name]
    if want == NA:
        with pytest.raises(NotAllowed) as ei:
            p.handle(ev, 2000.0)
        assert ei.value.state == state
        assert ei.value.allowed == p.allowed_actions()
        assert state in str(ei.value)
        assert p.snapshot() == before  # nothing changed
    else:
        trs = p.handle(ev, 2000.0)
        assert p.state == want
        if want != state:
            assert len(trs) == 1
            tr = trs[0]
            assert (tr.from_state, tr.to_state, tr.host_t) == (state, want, 2000.0)
            assert tr.reason
            assert tr.actor == ("tester" if name in ACTIONS else "daemon")
            assert p.transitions[-1] == tr
        else:
            assert trs == []


def test_allowed_actions_per_state():
    assert drive("armed").allowed_actions() == ("locked", "abort")
    assert drive("plate_start").allowed_actions() == ("abort",)
    assert drive("ready").allowed_actions() == ("unlocked", "abort")
    assert drive("motion").allowed_actions() == ("locked", "abort")
    assert drive("plate_stop").allowed_actions() == ("abort",)
    assert drive("complete").allowed_actions() == ()


def test_full_path_records_every_transition_and_texts():
    p = DatasetProtocol("B")
    assert p.next_action() == "Lock the IMU on plate B"
    p.handle(Action("locked", "ann"), 1.0)
    assert p.recording and p.t_record_start is None  # no device time seen yet
    p.handle(Tick(10.0), 1.5)
    assert p.t_record_start == 10.0
    p.handle(Stillness(10.0, True, 0.5), 2.0)
    # Rest counts from the lock (device time 10.0 is the first seen), not before.
    assert p.rest_elapsed() == pytest.approx(0.0)
    p.handle(Stillness(12.0, True, 2.5), 3.0)
    assert p.next_action() == "Hold still - 3 s"
    p.handle(Stillness(15.0, True, 5.5), 4.0)
    assert p.state == "ready" and p.next_action() == "Unlock and move"
    p.handle(Action("unlocked", "ann"), 5.0)
    assert p.next_action() == "Move the IMU"
    p.handle(Stillness(16.0, False), 6.0)
    assert p.next_action() == "Re-lock on plate B"
    p.handle(Stillness(40.0, True, 1.0), 7.0)
    p.handle(Action("locked", "ann"), 8.0)
    assert p.state == "plate_stop" and p.t_locked_end == 40.0
    p.handle(Stillness(44.0, True, 5.0), 9.0)
    assert p.state == "plate_stop" and p.next_action() == "Hold still - 1 s"
    p.handle(Stillness(45.0, True, 6.0), 10.0)
    assert p.state == "complete" and not p.recording
    path = [(t.from_state, t.to_state, t.actor, t.device_t, t.host_t) for t in p.transitions]
    assert path == [
        ("armed", "plate_start", "ann", None, 1.0),
        ("plate_start", "ready", "daemon", 15.0, 4.0),
        ("ready", "motion", "ann", 15.0, 5.0),
        ("motion", "plate_stop", "ann", 40.0, 8.0),
        ("plate_stop", "complete", "daemon", 45.0, 10.0),
    ]


def test_rest_before_lock_does_not_count():
    p = DatasetProtocol("A")
    p.handle(Stillness(100.0, True, 50.0), 0)
    p.handle(Action("locked"), 0)
    p.handle(Stillness(104.9, True, 54.9), 0)
    assert p.state == "plate_start"
    assert p.rest_elapsed() == pytest.approx(4.9)
    p.handle(Stillness(105.0, True, 55.0), 0)
    assert p.state == "ready"


def test_moving_resets_rest():
    p = drive("plate_start")
    p.handle(Stillness(4.0, True, 4.0), 0)
    p.handle(Stillness(4.1, False), 0)
    p.handle(Stillness(8.0, True, 3.0), 0)
    assert p.state == "plate_start" and p.rest_elapsed() == pytest.approx(3.0)


def reason_of(p: DatasetProtocol) -> str:
    assert p.state == "rejected"
    return p.reason


def test_rule_moved_before_unlocked():
    p = drive("ready")
    p.handle(Stillness(7.0, False), 0)
    assert "before 'unlocked'" in reason_of(p)


def test_rule_no_motion_after_unlocked_timeout():
    p = drive("ready", ProtocolConfig(motion_start_timeout_s=10.0))
    p.handle(Action("unlocked"), 0)
    p.handle(Stillness(14.0, True, 9.0), 0)
    assert p.state == "motion"
    p.handle(Tick(15.1), 0)
    assert "no motion seen within 10 s" in reason_of(p)


def test_motion_start_deferred_by_the_simulated_bench():
    # The simulated bench generates ahead of the pipeline: its motion starts at device time
    # 30, not at the unlock's 5; the timeout counts from 30 (a late motion is not "none").
    p = drive("ready", ProtocolConfig(motion_start_timeout_s=10.0))
    p.handle(Action("unlocked"), 0)
    p.motion_starts_at(30.0)
    p.motion_starts_at(20.0)  # never earlier than already declared
    p.handle(Tick(39.9), 0)
    assert p.state == "motion"
    p.handle(Stillness(32.0 + 8.0, False), 0)
    assert p.state == "motion" and p.motion_seen
    q = drive("ready", ProtocolConfig(motion_start_timeout_s=10.0))
    q.handle(Action("unlocked"), 0)
    q.handle(Tick(15.1), 0)  # without the deferral the same bench is rejected
    assert "no motion seen within 10 s" in reason_of(q)
    with pytest.raises(NotAllowed):
        drive("ready").motion_starts_at(30.0)  # only after "unlocked"


def test_rule_locked_without_motion():
    p = drive("ready")
    p.handle(Action("unlocked"), 0)
    p.handle(Stillness(6.0, True, 1.0), 0)
    p.handle(Action("locked"), 0)
    assert "no motion seen" in reason_of(p)


def test_rule_motion_too_long():
    p = drive("ready", ProtocolConfig(max_motion_s=20.0, motion_start_timeout_s=5.0))
    p.handle(Action("unlocked"), 0)
    p.handle(Stillness(6.0, False), 0)
    p.handle(Tick(24.9), 0)
    assert p.state == "motion"
    p.handle(Tick(25.1), 0)
    assert "longer than the maximum 20 s" in reason_of(p)


def test_rule_motion_too_long_checked_at_lock():
    p = drive("ready")
    p.handle(Action("unlocked"), 0)
    p.handle(Stillness(6.0, False), 0)
    p.handle(Stillness(70.0, True, 1.0), 0)  # verdict itself crosses the limit
    assert "longer than the maximum 60 s" in reason_of(p)


def test_rule_locked_while_moving():
    p = drive("ready")
    p.handle(Action("unlocked"), 0)
    p.handle(Stillness(8.0, False), 0)
    p.handle(Action("locked"), 0)
    assert reason_of(p) == "'locked' declared while still moving"


@pytest.mark.parametrize("state", ["plate_start", "plate_stop"])
def test_rule_never_came_to_rest(state):
    p = drive(state, ProtocolConfig(rest_timeout_s=30.0))
    t0 = p.device_t
    p.handle(Stillness(t0 + 10.0, False), 0)
    p.handle(Tick(t0 + 29.9), 0)
    assert p.state == state
    p.handle(Tick(t0 + 30.1), 0)
    assert "never came to rest" in reason_of(p)


@pytest.mark.parametrize(
    "field,words", [("gaps", "sample gaps"), ("crc_errors", "CRC errors"),
                    ("invalid", "status-invalid samples"), ("bus_errors", "CAN bus errors")]
)
def test_rule_fault_limits(field, words):
    cfg = ProtocolConfig(**{f"max_{field}": 2})
    p = drive("motion", cfg)
    p.handle(Faults(13.0, **{field: 2}), 0)
    assert p.state == "motion" and p.counts[field] == 2
    p.handle(Faults(13.1, **{field: 1}), 0)
    assert reason_of(p) == f"3 {words} inside the dataset exceed the limit of 2"


def test_faults_while_armed_do_not_count():
    p = drive("armed")
    p.handle(Faults(0.0, gaps=5), 0)
    assert p.counts["gaps"] == 0 and p.state == "armed"


def test_interrupted_and_aborted_reasons():
    p = drive("motion")
    p.handle(DeviceLost(13.0, "serial port closed"), 0)
    assert (p.state, p.reason) == ("interrupted", "serial port closed")
    p = drive("plate_stop")
    p.handle(DaemonStop(), 0)
    assert (p.state, p.reason) == ("interrupted", "daemon stopped")
    p = drive("ready")
    p.handle(Action("abort", "bob"), 0)
    assert (p.state, p.reason) == ("aborted", "aborted by bob")
    assert "start a new dataset" in p.next_action()


def test_device_time_going_back_changes_nothing():
    p = drive("motion")
    before = p.snapshot()
    with pytest.raises(ValueError, match="device time went back"):
        p.handle(Tick(1.0), 0)
    assert p.snapshot() == before


def test_bad_inputs_are_clear():
    with pytest.raises(ValueError, match="action must be one of"):
        drive("armed").action("lock", 0.0)
    with pytest.raises(ValueError, match="faults.gaps"):
        Faults(0.0, gaps=-1)
    with pytest.raises(ValueError, match="protocol.max_motion_s"):
        ProtocolConfig(max_motion_s=0)
    with pytest.raises(ValueError, match="rest_timeout_s"):
        ProtocolConfig(min_rest_s=10, rest_timeout_s=5)


def _random_event(name: str, t: float, still_for: float):
    return {
        "locked": Action("locked", "h"), "unlocked": Action("unlocked", "h"),
        "abort": Action("abort", "h"), "stop": Action("stop", "h"),
        "still": Stillness(t, True, still_for),
        "moving": Stillness(t, False), "faults": Faults(t, gaps=1),
        "device_lost": DeviceLost(t), "daemon_stop": DaemonStop(t), "tick": Tick(t),
    }[name]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(EVENT_NAMES), st.floats(0.0, 20.0),
                          st.floats(0.0, 30.0)), max_size=40))
def test_random_event_sequences_keep_invariants(steps):
    p = DatasetProtocol("A", ProtocolConfig(max_gaps=3))
    t = 0.0
    for name, dt, still_for in steps:
        t += dt
        ev = _random_event(name, t, still_for)
        before = p.snapshot()
        was_terminal = p.terminal
        try:
            trs = p.handle(ev, t)
        except NotAllowed as err:
            assert p.snapshot() == before and err.state == before["state"]
            assert (before["state"], name) not in TRANSITIONS
            continue
        assert not was_terminal  # final states accept nothing
        assert p.state in STATES and len(trs) <= 1
        for tr in trs:
            assert tr.from_state == before["state"] and tr.to_state == p.state and tr.reason
    # The stored chain of transitions is connected from armed to the current state.
    states = ["armed"] + [tr.to_state for tr in p.transitions]
    assert [tr.from_state for tr in p.transitions] == states[:-1] and states[-1] == p.state
    assert p.recording == (p.state in ("plate_start", "ready", "motion", "plate_stop"))


def test_clock_drift_beyond_the_limit_rejects_a_recording_dataset():
    from benchd.protocol import PLATE_START, REJECTED

    p = DatasetProtocol("A", ProtocolConfig(max_clock_drift_ppm=2000.0))
    p.action("locked", 0.0, "tech")
    assert p.state == PLATE_START
    p.handle(Faults(1.0, clock_drift_ppm=1500.0), 1.0)  # within the limit: keeps recording
    assert p.state == PLATE_START
    out = p.handle(Faults(2.0, clock_drift_ppm=-38000.0), 2.0)
    assert p.state == REJECTED and out[-1].to_state == REJECTED
    assert "device clock runs -38000 ppm" in out[-1].reason
    with pytest.raises(ValueError, match="clock_drift_ppm"):
        Faults(3.0, clock_drift_ppm=float("nan"))
