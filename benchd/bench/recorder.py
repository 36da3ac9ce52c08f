"""The recorder: the active dataset, its protocol, its sample file, its seal.

The ``pipeline`` thread takes the acquisition's steps (:class:`~benchd.bench.handoff.Rows`,
:class:`~benchd.bench.handoff.Outage`) in device-time order: stillness verdicts, the link
faults handed with the rows (sample gaps, CRC errors, clock warnings, bus errors),
status-invalid samples and device-time ticks feed the protocol, then the rows inside the
recording window go to the dataset's :class:`~benchd.samplefile.SampleWriter`.  Stillness
and recording share one ring reader on purpose: the window is cut at exactly the device
times of the protocol's transitions.

The protocol object is the only place the protocol is enforced; the recorder carries out
what its transitions mean: open the sample file at ``plate_start``, seal it (fsync + sha256,
stored in the same transaction as the final transition) at a final state, and on a
simulated bench tell the simulated IMU to sit on the plate at "locked" (from ``armed``) and
to run its next motion at "unlocked".  Outcomes go to :class:`Persistence`, events to the
publisher it is given; others read it through :meth:`Recorder.snapshot`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchd.bench.errors import BenchBusy, BenchLocked, RecordingError, StorageUnavailable
from benchd.bench.handoff import (
    DatasetSnapshot,
    Deferred,
    Feed,
    Outage,
    Publisher,
    Rows,
    Stamped,
    Step,
)
from benchd.bench.persist import Persistence
from benchd.guards import crashpoint
from benchd.noise_run import static_quality
from benchd.protocol import (
    ARMED,
    TERMINAL_STATES,
    DaemonStop,
    DatasetProtocol,
    DeviceLost,
    Faults,
    NotAllowed,
    ProtocolConfig,
    Stillness,
    Tick,
    Transition,
)
from benchd.samplefile import SampleFileError, SampleWriter
from benchd.settings import Settings
from benchd.stillness import StillnessDetector
from benchd.storage import InvalidInput, Storage
from benchd.stores.rows import CampaignDetail
from drivers.frames import SAMPLE_DTYPE
from drivers.link import BusErrors, ClockWarning, CrcErrors, SampleGap
from drivers.sim.control import SimControl
from solver.earth import OMEGA_IE, STANDARD_G, Site


@dataclass
class ActiveDataset:
    id: int
    campaign_id: int
    plate: str
    sample_kind: str
    rate_hz: float
    path: Path
    protocol: DatasetProtocol
    writer: SampleWriter | None = None
    pending_seal: Transition | None = None
    t_min: float = -np.inf  # simulated bench: first device time on the plate


@dataclass
class _FaultSum:
    """Link faults after the recording start, summed for one protocol report."""

    gaps: int = 0
    crc_errors: int = 0
    clock_drift_ppm: float | None = None  # the latest clock warning
    bus_errors: int = 0


def _sum_faults(faults: tuple[Stamped, ...], t_from: float | None) -> _FaultSum:
    """Those after ``t_from`` (the recording start); earlier ones happened while idle or
    armed, even when "locked" came before the recorder saw them: they do not count."""
    out = _FaultSum()
    lo = -np.inf if t_from is None else t_from
    for f in faults:
        if f.t <= lo:
            continue
        match f.event:
            case SampleGap():
                out.gaps += 1
            case CrcErrors(count=n):
                out.crc_errors += n
            case ClockWarning(drift_ppm=d):
                out.clock_drift_ppm = d
            case BusErrors(counts=counts):
                # A bus-off is an outage (its LinkLost follows), not a fault count.
                out.bus_errors += sum(n for k, n in counts.items() if k != "bus_off")
    return out


class Recorder:
    def __init__(self, settings: Settings, storage: Storage, limits: ProtocolConfig,
                 persist: Persistence, publisher: Publisher, stop: threading.Event) -> None:
        self.settings = settings
        self.storage = storage
        self.limits = limits
        self.sample_dir = settings.data_dir / "samples"
        self._persist = persist
        self._publisher = publisher
        self._stop = stop
        self._lock = threading.RLock()  # serializes the protocol, the writer and storage
        self._active: ActiveDataset | None = None
        self._detector: StillnessDetector | None = None
        self._sim: SimControl | None = None
        self._plans: dict[int, Any] = {}  # campaign id -> its plan (never changes)

    # --- reading (no lock: a GET answers even while a storage write is retried) ----------
    def snapshot(self) -> DatasetSnapshot | None:
        a = self._active
        return None if a is None else _snapshot(a)

    def stillness(self) -> dict[str, Any] | None:
        d = self._detector
        return d.last.to_dict() if d is not None and d.last is not None else None

    # --- set-up ---------------------------------------------------------------------------
    def device_opened(self, rate_hz: float, sample_kind: str, sim: SimControl | None) -> None:
        with self._lock:
            self._sim = sim
            if self._detector is None:
                self._detector = StillnessDetector(rate_hz, sample_kind, STANDARD_G, OMEGA_IE)

    def exclusive(self) -> _Exclusive:
        """The bench lock for an action: waited for a few seconds at most (a storage write
        being retried under it must not pile up API threads)."""
        return _Exclusive(self._lock, self.settings.action_wait_s)

    # --- the technician (callers hold exclusive()) ----------------------------------------
    def refuse_if_active(self) -> None:
        a = self._active
        if a is not None and not a.protocol.terminal:
            raise BenchBusy(
                f"dataset {a.id} is active in state {a.protocol.state!r} on this bench; "
                "finish or abort it first",
                state=a.protocol.state, active_dataset=a.id,
                allowed_actions=list(a.protocol.allowed_actions()))

    def check_plate(self, plate: str) -> None:
        """A simulated IMU can only sit on plates it knows: refuse others at arm time (422),
        before anything is stored, instead of failing at "locked" halfway through a
        transition (memory and storage would then disagree)."""
        if self._sim is not None and plate not in self._sim.plates:
            raise InvalidInput(
                f"plate: the simulated IMU has no plate {plate!r}; its plates are "
                f"{sorted(self._sim.plates)}")

    def arm(self, campaign_id: int, camp: CampaignDetail, proto: DatasetProtocol,
            rate_hz: float, actor: str, duration_s: float | None) -> int:
        did = self.storage.create_dataset(campaign_id, proto.plate, actor=actor).id
        path = self.sample_dir / f"campaign{campaign_id}" / f"ds{did:04d}.bsmp"
        if path.exists():
            # A file of that name belongs to another dataset (the database was restored
            # from an older backup): never touch it, record under a unique name.
            path = path.with_name(f"ds{did:04d}-{time.time_ns():x}.bsmp")
        self.storage.set_sample_path(did, str(path))
        if proto.dataset_kind != "plate":  # it travels in the row's quality (no schema change)
            self.storage.update_dataset_state(
                did, "armed", quality=static_quality(duration_s), actor=actor)
        a = ActiveDataset(did, campaign_id, proto.plate, camp.sample_kind, rate_hz,
                          path, proto)
        self._active = a
        self._detector = StillnessDetector.for_site(Site(**camp.site), rate_hz, a.sample_kind)
        self._publish(a)
        return a.id

    def act(self, dataset_id: int, action: str, actor: str) -> None:
        a = self._active
        if a is None or a.id != dataset_id:
            d = self.storage.get_dataset(dataset_id, with_transitions=False)  # 404
            raise NotAllowed(d.state, action, ())
        p = a.protocol
        if action == "locked" and p.state == ARMED and self._sim is not None \
                and self._sim.moving:
            # The simulated IMU cannot be put on the plate while its last motion runs on
            # (a dataset that ended mid-motion): refuse before anything changes.
            raise BenchBusy(
                "the simulated IMU is still moving (the motion of the last dataset runs "
                "on); lock once it has stopped", state=p.state,
                allowed_actions=list(p.allowed_actions()))
        if action == "locked" and p.state == ARMED and a.writer is None:
            a.writer = self._open_writer(a)  # may raise RecordingError: nothing changed
        self._apply(a, p.action(action, time.time(), actor))  # NotAllowed -> 409

    def stop_dataset(self) -> None:
        """The daemon stops: the active dataset ends interrupted (samples kept, sealed)."""
        with self._lock:
            a = self._active
            if a is not None and not a.protocol.terminal:
                self._apply(a, a.protocol.handle(DaemonStop(detail="daemon stopped"),
                                                 time.time()))

    # --- the pipeline thread --------------------------------------------------------------
    def run(self, feed: Feed) -> None:
        """The pipeline: the feed's steps until stopped."""
        while not self._stop.is_set():
            self._persist.sync_due()
            for step in feed.next(0.2):
                self.take(step)

    def take(self, step: Step) -> None:
        match step:
            case Outage(detail=detail):
                with self._lock:
                    a = self._active
                    if a is not None and not a.protocol.terminal:
                        self._apply(a, a.protocol.handle(DeviceLost(detail=detail),
                                                         time.time()))
            case Rows():
                self._process(step)

    def _process(self, step: Rows) -> None:
        batch = step.rows
        with self._lock:
            det = self._detector
            verdicts = det.feed(batch) if det is not None else []
            a = self._active
            if a is None or a.protocol.terminal:
                return  # link faults while idle belong to no dataset
            p, now, t_end = a.protocol, time.time(), step.t_end
            # Device time must not go back: verdicts (window ends inside this batch) first,
            # then faults and the tick at the batch end.
            for v in verdicts:
                if p.terminal:
                    break
                t = v.t if p.device_t is None else max(v.t, p.device_t)
                self._apply(a, p.handle(Stillness(t, v.still, v.still_for), now), True)
            if p.recording:  # faults before "locked" do not count
                lf = _sum_faults(step.faults, p.t_record_start)
                gaps = lf.gaps + (1 if step.ring_lost else 0)  # lost in the ring: a gap too
                invalid = int(np.count_nonzero(~batch["valid"]))
                # Clock warnings come from real-time devices only (the driver knows).
                drift = lf.clock_drift_ppm
                if drift is not None and abs(drift) <= self.limits.max_clock_drift_ppm:
                    drift = None  # within the limit: nothing to report
                if gaps or invalid or lf.crc_errors or lf.bus_errors or drift is not None:
                    self._apply(a, p.handle(Faults(
                        t_end, gaps, lf.crc_errors, invalid, drift, lf.bus_errors), now), True)
            if not p.terminal:
                self._apply(a, p.handle(Tick(t_end), now), True)
            self._record(a, batch)
            if a.pending_seal is not None:
                self._seal(a, a.pending_seal)

    def _record(self, a: ActiveDataset, batch: np.ndarray) -> None:
        """Write the part of ``batch`` inside the recording window (t_record_start, t_end]."""
        p, w = a.protocol, a.writer
        if w is None or w.closed or p.t_record_start is None:
            return
        t = batch["t_device"]
        mask = t > max(p.t_record_start, a.t_min)
        if p.terminal and p.t_end is not None:
            mask &= t <= p.t_end
        rows = batch[mask]
        if rows.size:
            try:
                w.append(np.ascontiguousarray(rows, dtype=SAMPLE_DTYPE))
            except (OSError, SampleFileError) as err:
                # Disk full: the file keeps whole records (the writer cut the torn one); the
                # dataset ends interrupted with the reason, sealed with what was written.
                self._apply(a, p.handle(DaemonStop(
                    detail=f"recording stopped: cannot write the sample file ({_why(err)})"),
                    time.time()), True)

    # --- transitions (the lock held) ------------------------------------------------------
    def _apply(self, a: ActiveDataset, trs: list[Transition], defer_seal: bool = False) -> None:
        """Carry out what the protocol decided.  The pipeline defers sealing until it has
        written the batch's samples up to the end time."""
        sim = self._sim
        for tr in trs:
            if tr.from_state == ARMED and tr.to_state not in TERMINAL_STATES:
                if a.writer is None:
                    a.writer = self._open_writer(a)
                if sim is not None:
                    # The simulated IMU generates ahead of what the pipeline has processed:
                    # samples before this device time are still off the plate.
                    sim.sit(a.plate)
                    a.t_min = sim.generated_until()
            if tr.to_state == "motion" and sim is not None:
                sim.start_motion(self._planned_motion(a))
                a.protocol.motion_starts_at(sim.generated_until())
            self._publisher.transition(a.id, tr)
            if tr.to_state in TERMINAL_STATES and a.writer is not None:
                if defer_seal:
                    a.pending_seal = tr
                else:
                    self._seal(a, tr)
                continue
            try:
                self._persist.transition(a.id, tr, dict(a.protocol.counts))
            except StorageUnavailable as err:
                self._storage_failed(a, err)
                break
        if trs:
            self._publish(a)

    def _planned_motion(self, a: ActiveDataset) -> Any:
        """The campaign plan's motion for this dataset (simulated bench), else None."""
        from benchd.plan_progress import campaign_plan, planned_motion

        try:
            if a.campaign_id not in self._plans:
                self._plans[a.campaign_id] = campaign_plan(
                    self.storage.get_campaign(a.campaign_id).model_dump())
            plan = self._plans[a.campaign_id]
            return None if plan is None else planned_motion(
                plan, [d.model_dump() for d in self.storage.list_datasets(a.campaign_id)], a.id)
        except Exception:  # noqa: BLE001 - the simulator then runs its own plan's motion
            return None

    def _storage_failed(self, a: ActiveDataset, err: StorageUnavailable) -> None:
        """A transition could not be stored: the dataset ends ``interrupted`` (in memory at
        once, in the database as soon as it accepts writes), its file sealed with what was
        written.  Nothing waits any longer under the bench lock."""
        p = a.protocol
        if not p.terminal:
            for tr in p.handle(DaemonStop(detail=f"recording stopped: {err}"), time.time()):
                self._publisher.transition(a.id, tr)
        checksum, n = None, 0
        if a.writer is not None:
            n = a.writer.n_samples
            if not a.writer.closed:
                try:
                    info = a.writer.seal()
                    checksum, n = info.sha256, info.n_samples
                except OSError:
                    pass  # whole records stay on disk; the next start-up's recovery seals it
        a.pending_seal = None
        self._defer(a, p.transitions[-1], checksum, n, err)

    def _defer(self, a: ActiveDataset, tr: Transition, checksum: str | None, n: int,
               err: StorageUnavailable) -> None:
        self._persist.defer(a.id, Deferred(tr.to_state, tr.reason, tr.device_t, checksum, n,
                                           dict(a.protocol.counts), str(err),
                                           len(a.protocol.transitions)))

    def _seal(self, a: ActiveDataset, tr: Transition) -> None:
        assert a.writer is not None
        a.pending_seal = None
        try:
            info = a.writer.seal()
        except OSError as err:  # fsync failed (disk full on some filesystems)
            self._defer(a, tr, None, a.writer.n_samples, StorageUnavailable(
                f"cannot seal the sample file ({err.strerror or err})", "full"))
            return
        crashpoint("seal")  # the file is fsync'd and closed, the database not yet written
        try:
            self._persist.seal(a.id, info.sha256, info.n_samples, tr, dict(a.protocol.counts))
        except StorageUnavailable as err:
            self._defer(a, tr, info.sha256, info.n_samples, err)
        self._publish(a)

    def _open_writer(self, a: ActiveDataset) -> SampleWriter:
        try:
            return SampleWriter(a.path, {
                "sample_kind": a.sample_kind, "sample_rate_hz": a.rate_hz, "dataset_id": a.id,
                "campaign_id": a.campaign_id, "plate": a.plate,
                "dataset_kind": a.protocol.dataset_kind, "duration_s": a.protocol.duration_s})
        except (OSError, SampleFileError) as err:  # disk full, read-only: refuse first
            try:
                if isinstance(err, OSError):
                    a.path.unlink()
            except OSError:
                pass  # never created
            raise RecordingError(
                f"cannot create the sample file {a.path}: {_why(err)}; "
                "free disk space, then lock again") from None

    def _publish(self, a: ActiveDataset) -> None:
        self._publisher.dataset(_snapshot(a))


def _snapshot(a: ActiveDataset) -> DatasetSnapshot:
    p = a.protocol
    proto = p.snapshot()
    proto.pop("transitions", None)
    return DatasetSnapshot(
        id=a.id, campaign_id=a.campaign_id, state=p.state, terminal=p.terminal,
        n_samples=a.writer.n_samples if a.writer else None, protocol=proto,
        next_action=p.next_action(), allowed_actions=p.allowed_actions(), still=p.still,
        rest_elapsed_s=p.rest_elapsed(), rest_remaining_s=p.rest_remaining(),
        min_rest_s=p.config.min_rest_s, t_min=a.t_min)


def _why(err: OSError | SampleFileError) -> str:
    return (err.strerror if isinstance(err, OSError) else None) or str(err)


class _Exclusive:
    def __init__(self, lock: threading.RLock, wait_s: float) -> None:
        self._lock, self._wait_s = lock, wait_s

    def __enter__(self) -> None:
        if not self._lock.acquire(timeout=self._wait_s):
            raise BenchLocked(
                "the bench is busy storing a transition (database locked or full); "
                "nothing was changed, try again")

    def __exit__(self, *exc: object) -> None:
        self._lock.release()
