"""The plate-start / plate-stop protocol of one dataset: a pure state machine, no I/O, no clock.

The daemon feeds a :class:`DatasetProtocol` events; the object answers with the list of
:class:`Transition` records it made (possibly empty) and never touches files, sockets or
clocks.  Device time (seconds, the IMU's own clock) comes inside the events; host time
(unix seconds) is passed to :meth:`DatasetProtocol.handle` by the caller.

The states (``armed -> plate_start -> ready -> motion -> plate_stop -> complete``, the terminal
``aborted`` / ``rejected`` / ``interrupted``, and ``static``) and their contract are in
:mod:`benchd.protocol_events`, with the events and the transition record.

Dataset kinds (:data:`DATASET_KINDS`): ``plate`` (the plate-to-plate dataset above) and
``static`` (armed -> locked -> ``static`` -> complete on "stop" or after ``duration_s`` of
device time; rules: no motion once at rest, at rest within ``rest_timeout_s`` of "locked",
no gaps / CRC errors / invalid samples beyond the limits).  A static run is stored like any
dataset; it feeds the noise report (``benchd noise``), never a calibration solve.

The limits (:class:`ProtocolConfig`) are in :mod:`benchd.protocol_config`; this module is
the machine and its one table.

:data:`TRANSITIONS` is the one explicit table: ``(state, event name) -> handler``.  A pair
not in the table is forbidden: :meth:`DatasetProtocol.handle` raises :class:`NotAllowed`
(carrying the current state and the allowed technician actions) and changes nothing.

Rules (each rejection carries a reason in words)
------------------------------------------------
* moved after the start rest was satisfied but before "unlocked" (``moving`` in ``ready``);
* no motion seen within ``motion_start_timeout_s`` of "unlocked", or "locked" with no motion seen;
* motion ("unlocked" to "locked") longer than ``max_motion_s`` (default 60 s, the paper's
  small-error assumption);
* "locked" declared while the stillness detector still says moving;
* never came to rest within ``rest_timeout_s`` of entering ``plate_start`` / ``plate_stop``;
* sample gaps, CRC errors, status-invalid samples or CAN bus errors (error frames of
  class error-passive, error-warning, arbitration lost or other; a bus-off is an outage,
  ``device_lost``) while recording beyond the limits (default: none allowed).

The rest is counted from the later of the state's entry and the start of the current still
run, so a rest that began before "locked" does not count.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from benchd.protocol_config import ProtocolConfig
from benchd.protocol_events import (
    ABORTED,
    ACTIONS,
    ACTIVE_STATES,
    ARMED,
    COMPLETE,
    DATASET_KINDS,
    EVENT_NAMES,
    INTERRUPTED,
    MOTION,
    PLATE_START,
    PLATE_STOP,
    READY,
    RECORDING_STATES,
    REJECTED,
    STATES,
    STATIC,
    TERMINAL_STATES,
    Action,
    DaemonStop,
    DeviceLost,
    Event,
    Faults,
    NotAllowed,
    Stillness,
    Tick,
    Transition,
)

# ---- the machine --------------------------------------------------------------------------

Outcome = tuple[str, str] | None  # (next state, reason) or None to stay
Handler = Callable[["DatasetProtocol", Any], Outcome]


class DatasetProtocol:
    """The protocol of one dataset on ``plate``.  Not thread-safe: the daemon serializes.

    ``dataset_kind`` ``"static"`` makes it a static noise run, ended by "stop" or, when
    ``duration_s`` is given, after that many device seconds of recording."""

    def __init__(self, plate: str, config: ProtocolConfig | None = None,
                 dataset_kind: str = "plate", duration_s: float | None = None) -> None:
        if dataset_kind not in DATASET_KINDS:
            raise ValueError(
                f"dataset kind must be one of {DATASET_KINDS}, got {dataset_kind!r}"
            )
        if duration_s is not None and (dataset_kind != "static" or not duration_s > 0):
            raise ValueError(f"duration_s is for static runs and must be > 0, got {duration_s!r}")
        self.dataset_kind = dataset_kind
        self.duration_s = None if duration_s is None else float(duration_s)
        self.plate = plate
        self.config = config or ProtocolConfig()
        self.state = ARMED
        self.reason = ""
        self.transitions: list[Transition] = []
        self.device_t: float | None = None  # last device time seen
        self.entered_t: float | None = None  # device time of entering the current state
        self.still = False
        self.still_since: float | None = None
        self.motion_seen = False
        self.t_record_start: float | None = None
        self.t_unlocked: float | None = None
        self.t_locked_end: float | None = None
        self.t_end: float | None = None
        self.counts = {"gaps": 0, "crc_errors": 0, "invalid": 0, "bus_errors": 0}
        self.static_at_rest = False  # a static run has been still since "locked"
        self._end_at: float | None = None  # device time a pending transition happens at

    # -- public API -----------------------------------------------------------------------

    def motion_starts_at(self, t: float) -> None:
        """The motion after "unlocked" starts at device time ``t``, later than the unlock's:
        the simulated bench generates samples ahead of the pipeline and starts its motion at
        the end of what it has generated, so the motion-start timeout and the motion-length
        limit count from there (on a real bench nobody calls this: the unlock's device time
        is when the IMU is free to move)."""
        if self.state != MOTION or self.t_unlocked is None:
            raise NotAllowed(self.state, "motion_starts_at", self.allowed_actions())
        self.t_unlocked = max(self.t_unlocked, float(t))

    def allowed_actions(self) -> tuple[str, ...]:
        return tuple(a for a in ACTIONS if (self.state, a) in TRANSITIONS)

    def allows(self, event_name: str) -> bool:
        return (self.state, event_name) in TRANSITIONS

    @property
    def recording(self) -> bool:
        return self.state in RECORDING_STATES

    @property
    def terminal(self) -> bool:
        return self.state in TERMINAL_STATES

    def handle(self, event: Event, host_t: float) -> list[Transition]:
        """Apply one event; returns the transitions made (empty if the state did not change).

        Raises :class:`NotAllowed` (nothing changed) for a pair not in :data:`TRANSITIONS`,
        ``ValueError`` (nothing changed) for malformed events or device time going back.
        """
        name = event.event_name
        if name not in EVENT_NAMES:
            raise ValueError(f"unknown event kind {name!r}; expected one of {EVENT_NAMES}")
        handler = TRANSITIONS.get((self.state, name))
        if handler is None:
            raise NotAllowed(self.state, name, self.allowed_actions())
        t = getattr(event, "t", None)
        if t is not None and self.device_t is not None and t < self.device_t:
            raise ValueError(
                f"device time went back from {self.device_t} to {t} on event {name!r}"
            )
        if t is not None:
            self.device_t = float(t)
            # An action before any device time was seen: its state starts at the first one.
            if self.entered_t is None and self.state != ARMED:
                self.entered_t = self.device_t
            if self.t_record_start is None and self.recording:
                self.t_record_start = self.device_t
        outcome = handler(self, event)
        if outcome is None:
            return []
        to_state, reason = outcome
        actor = event.actor if isinstance(event, Action) else "daemon"
        return [self._move(to_state, reason, actor, host_t)]

    def action(self, action: str, host_t: float, actor: str = "technician") -> list[Transition]:
        """Convenience for the API: a technician action at the last device time seen."""
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {list(ACTIONS)}, got {action!r}")
        return self.handle(Action(action, actor), host_t)

    def rest_elapsed(self) -> float:
        """Device seconds of qualifying rest in ``plate_start`` / ``plate_stop`` (else 0)."""
        if self.state not in (PLATE_START, PLATE_STOP) or not self.still:
            return 0.0
        if self.still_since is None or self.entered_t is None or self.device_t is None:
            return 0.0
        return max(0.0, self.device_t - max(self.still_since, self.entered_t))

    def rest_remaining(self) -> float:
        return max(0.0, self.config.min_rest_s - self.rest_elapsed())

    def recorded_s(self) -> float:
        """Device seconds since recording started (0 before)."""
        if self.t_record_start is None or self.device_t is None:
            return 0.0
        return max(0.0, self.device_t - self.t_record_start)

    def static_remaining(self) -> float | None:
        """Device seconds left of a static run with a set duration (None: until "stop")."""
        if self.duration_s is None:
            return None
        return max(0.0, self.duration_s - self.recorded_s())

    def next_action(self) -> str:
        """What the technician should do now, in words, for the page."""
        p = self.plate
        s = self.state
        if s == ARMED:
            return f"Lock the IMU on plate {p}"
        if s in (PLATE_START, PLATE_STOP):
            if not self.still:
                return "Hold still - waiting for rest"
            return f"Hold still - {int(-(-self.rest_remaining() // 1))} s"
        if s == READY:
            return "Unlock and move"
        if s == MOTION:
            return f"Re-lock on plate {p}" if self.motion_seen else "Move the IMU"
        if s == STATIC:
            if not self.still:
                return "Hold still - waiting for rest"
            left = self.static_remaining()
            return ("Hold still - recording; stop when done" if left is None
                    else f"Hold still - recording, {int(-(-left // 1))} s left")
        if s == COMPLETE:
            return "Dataset complete"
        return f"Dataset {s}: {self.reason} - start a new dataset"

    def snapshot(self) -> dict[str, Any]:
        """The state as plain data (for the API, the event stream and storage)."""
        return {
            "kind": self.dataset_kind,
            "duration_s": self.duration_s,
            "plate": self.plate,
            "state": self.state,
            "reason": self.reason,
            "next_action": self.next_action(),
            "allowed_actions": list(self.allowed_actions()),
            "recording": self.recording,
            "device_t": self.device_t,
            "still": self.still,
            "rest_elapsed_s": self.rest_elapsed(),
            "rest_remaining_s": self.rest_remaining()
            if self.state in (PLATE_START, PLATE_STOP)
            else None,
            "motion_seen": self.motion_seen,
            "t_record_start": self.t_record_start,
            "t_unlocked": self.t_unlocked,
            "t_locked_end": self.t_locked_end,
            "t_end": self.t_end,
            "counts": dict(self.counts),
            # Transitions made so far (0 while armed): the same number as the stored
            # transitions' last ``seq``, so a page keeps the highest snapshot whichever way
            # it came (docs/api.md "Transition sequence numbers").
            "transition_seq": len(self.transitions),
            "transitions": [tr.to_dict() for tr in self.transitions],
        }

    # -- internals ------------------------------------------------------------------------

    def _move(self, to_state: str, reason: str, actor: str, host_t: float) -> Transition:
        # A static run with a set duration ends exactly at its end time, even when the event
        # that noticed it came later (samples after it are not recorded).
        at, self._end_at = (self.device_t if self._end_at is None else self._end_at), None
        tr = Transition(at, float(host_t), self.state, to_state, reason, actor)
        self.transitions.append(tr)
        self.state = to_state
        self.entered_t = at
        if to_state in TERMINAL_STATES:
            self.reason = reason
            self.t_end = at
        return tr

    def _verdict(self, ev: Stillness) -> None:
        if ev.still:
            since = ev.t - max(0.0, float(ev.still_for))
            # Keep the earliest start of an unbroken still run.
            self.still_since = since if not self.still or self.still_since is None else min(
                self.still_since, since
            )
            self.still = True
        else:
            self.still = False
            self.still_since = None

    def _rest_timeout(self) -> Outcome:
        if self.entered_t is not None and self.device_t is not None:
            waited = self.device_t - self.entered_t
            if waited > self.config.rest_timeout_s and self.rest_elapsed() < self.config.min_rest_s:
                where = "after locking" if self.state == PLATE_START else "after re-locking"
                return REJECTED, (
                    f"never came to rest: no {self.config.min_rest_s:g} s of stillness within "
                    f"{self.config.rest_timeout_s:g} s {where} on plate {self.plate}"
                )
        return None

    def _motion_limits(self) -> Outcome:
        if self.t_unlocked is None or self.device_t is None:
            return None
        dt = self.device_t - self.t_unlocked
        if not self.motion_seen and dt > self.config.motion_start_timeout_s:
            return REJECTED, (
                f"no motion seen within {self.config.motion_start_timeout_s:g} s after 'unlocked'"
            )
        if dt > self.config.max_motion_s:
            return REJECTED, (
                f"motion longer than the maximum {self.config.max_motion_s:g} s "
                "(paper's small-error assumption); re-lock sooner"
            )
        return None

    # Handlers: each returns (next state, reason) or None to stay.

    def _h_lock_armed(self, ev: Action) -> Outcome:
        self.t_record_start = self.device_t
        if self.dataset_kind == "static":
            how = (f"for {self.duration_s:g} s" if self.duration_s is not None
                   else "until stopped")
            return STATIC, f"locked on plate {self.plate} by {ev.actor}: static run {how}"
        return PLATE_START, f"locked on plate {self.plate} by {ev.actor}"

    # static runs: at rest within rest_timeout_s of "locked", then no motion until the end
    def _static_end(self) -> Outcome:
        if self.duration_s is not None and self.recorded_s() >= self.duration_s:
            assert self.t_record_start is not None
            self._end_at = self.t_record_start + self.duration_s
            return COMPLETE, f"static run of {self.duration_s:g} s complete"
        if not self.static_at_rest and self.entered_t is not None and self.device_t is not None:
            if self.device_t - self.entered_t > self.config.rest_timeout_s:
                return REJECTED, (
                    f"never came to rest: not still within {self.config.rest_timeout_s:g} s "
                    f"after locking on plate {self.plate} (static run)")
        return None

    def _h_verdict_static(self, ev: Stillness) -> Outcome:
        was_at_rest = self.static_at_rest
        self._verdict(ev)
        if ev.still:
            self.static_at_rest = True
        elif was_at_rest:
            return REJECTED, (f"moved during the static run at {self.recorded_s():.1f} s "
                              "(a static run must stay still)")
        return self._static_end()

    def _h_tick_static(self, ev: Tick) -> Outcome:
        return self._static_end()

    def _h_stop_static(self, ev: Action) -> Outcome:
        return COMPLETE, f"static run stopped by {ev.actor} after {self.recorded_s():.1f} s"

    def _h_abort(self, ev: Action) -> Outcome:
        return ABORTED, f"aborted by {ev.actor}"

    def _h_verdict_armed(self, ev: Stillness) -> Outcome:
        self._verdict(ev)
        return None

    def _h_verdict_rest(self, ev: Stillness) -> Outcome:
        self._verdict(ev)
        if self.rest_elapsed() >= self.config.min_rest_s:
            if self.state == PLATE_START:
                return READY, f"start rest of {self.config.min_rest_s:g} s satisfied"
            return COMPLETE, f"end rest of {self.config.min_rest_s:g} s satisfied"
        return self._rest_timeout()

    def _h_tick_rest(self, ev: Tick) -> Outcome:
        return self._rest_timeout()

    def _h_still_ready(self, ev: Stillness) -> Outcome:
        self._verdict(ev)
        return None

    def _h_moving_ready(self, ev: Stillness) -> Outcome:
        self._verdict(ev)
        return REJECTED, "moved after the start rest was satisfied but before 'unlocked'"

    def _h_unlock(self, ev: Action) -> Outcome:
        self.t_unlocked = self.device_t
        self.motion_seen = False
        return MOTION, f"unlocked by {ev.actor}"

    def _h_verdict_motion(self, ev: Stillness) -> Outcome:
        self._verdict(ev)
        if not ev.still:
            self.motion_seen = True
        return self._motion_limits()

    def _h_tick_motion(self, ev: Tick) -> Outcome:
        return self._motion_limits()

    def _h_lock_motion(self, ev: Action) -> Outcome:
        limits = self._motion_limits()
        if limits is not None:
            return limits
        if not self.motion_seen:
            return REJECTED, "no motion seen after 'unlocked' before 'locked'"
        if not self.still:
            return REJECTED, "'locked' declared while still moving"
        self.t_locked_end = self.device_t
        return PLATE_STOP, f"re-locked on plate {self.plate} by {ev.actor}"

    def _h_tick_idle(self, ev: Tick) -> Outcome:
        return None

    def _h_faults_armed(self, ev: Faults) -> Outcome:
        return None  # not recording yet: faults before "locked" do not count

    def _h_faults(self, ev: Faults) -> Outcome:
        self.counts["gaps"] += ev.gaps
        self.counts["crc_errors"] += ev.crc_errors
        self.counts["invalid"] += ev.invalid
        self.counts["bus_errors"] += ev.bus_errors
        limits = (
            ("gaps", "sample gaps", self.config.max_gaps),
            ("crc_errors", "CRC errors", self.config.max_crc_errors),
            ("invalid", "status-invalid samples", self.config.max_invalid),
            ("bus_errors", "CAN bus errors", self.config.max_bus_errors),
        )
        for key, words, limit in limits:
            if self.counts[key] > limit:
                return REJECTED, (
                    f"{self.counts[key]} {words} inside the dataset exceed the limit of {limit}"
                )
        d, dmax = ev.clock_drift_ppm, self.config.max_clock_drift_ppm
        if d is not None and abs(d) > dmax:
            return REJECTED, (
                f"device clock runs {d:+.0f} ppm against host time (limit {dmax:g} ppm): its "
                "device time, and every rate and increment on it, cannot be trusted"
            )
        return None

    def _h_lost(self, ev: DeviceLost) -> Outcome:
        return INTERRUPTED, ev.detail or "device lost"

    def _h_stop(self, ev: DaemonStop) -> Outcome:
        return INTERRUPTED, ev.detail or "daemon stopped"


P = DatasetProtocol
# The one explicit transition table.  A missing pair is forbidden (NotAllowed, nothing changes).
TRANSITIONS: dict[tuple[str, str], Handler] = {
    (ARMED, "locked"): P._h_lock_armed,
    (ARMED, "abort"): P._h_abort,
    (ARMED, "still"): P._h_verdict_armed,
    (ARMED, "moving"): P._h_verdict_armed,
    (ARMED, "faults"): P._h_faults_armed,
    (ARMED, "device_lost"): P._h_lost,
    (ARMED, "daemon_stop"): P._h_stop,
    (ARMED, "tick"): P._h_tick_idle,
    (PLATE_START, "abort"): P._h_abort,
    (PLATE_START, "still"): P._h_verdict_rest,
    (PLATE_START, "moving"): P._h_verdict_rest,
    (PLATE_START, "faults"): P._h_faults,
    (PLATE_START, "device_lost"): P._h_lost,
    (PLATE_START, "daemon_stop"): P._h_stop,
    (PLATE_START, "tick"): P._h_tick_rest,
    (READY, "unlocked"): P._h_unlock,
    (READY, "abort"): P._h_abort,
    (READY, "still"): P._h_still_ready,
    (READY, "moving"): P._h_moving_ready,
    (READY, "faults"): P._h_faults,
    (READY, "device_lost"): P._h_lost,
    (READY, "daemon_stop"): P._h_stop,
    (READY, "tick"): P._h_tick_idle,
    (MOTION, "locked"): P._h_lock_motion,
    (MOTION, "abort"): P._h_abort,
    (MOTION, "still"): P._h_verdict_motion,
    (MOTION, "moving"): P._h_verdict_motion,
    (MOTION, "faults"): P._h_faults,
    (MOTION, "device_lost"): P._h_lost,
    (MOTION, "daemon_stop"): P._h_stop,
    (MOTION, "tick"): P._h_tick_motion,
    (PLATE_STOP, "abort"): P._h_abort,
    (PLATE_STOP, "still"): P._h_verdict_rest,
    (PLATE_STOP, "moving"): P._h_verdict_rest,
    (PLATE_STOP, "faults"): P._h_faults,
    (PLATE_STOP, "device_lost"): P._h_lost,
    (PLATE_STOP, "daemon_stop"): P._h_stop,
    (PLATE_STOP, "tick"): P._h_tick_rest,
    (STATIC, "stop"): P._h_stop_static,
    (STATIC, "abort"): P._h_abort,
    (STATIC, "still"): P._h_verdict_static,
    (STATIC, "moving"): P._h_verdict_static,
    (STATIC, "faults"): P._h_faults,
    (STATIC, "device_lost"): P._h_lost,
    (STATIC, "daemon_stop"): P._h_stop,
    (STATIC, "tick"): P._h_tick_static,
    # Terminal states accept nothing.
}
del P

# The protocol's public names, as before the vocabulary and the limits had modules of their own.
__all__ = [
    "ABORTED", "ACTIONS", "ACTIVE_STATES", "ARMED", "COMPLETE", "DATASET_KINDS", "EVENT_NAMES",
    "INTERRUPTED", "MOTION", "PLATE_START", "PLATE_STOP", "READY", "RECORDING_STATES",
    "REJECTED", "STATES", "STATIC", "TERMINAL_STATES", "TRANSITIONS", "Action", "DaemonStop",
    "DatasetProtocol", "DeviceLost", "Event", "Faults", "NotAllowed", "ProtocolConfig",
    "Stillness", "Tick", "Transition",
]
