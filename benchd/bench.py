"""The bench orchestrator: the driver, the ring buffer, its readers, and the protocol.

Threads (each owns its loop; all stop in :meth:`Bench.stop`):

``acquire``   ``driver.read()`` -> ring buffer.  Nothing else: it never waits on disk, the
              database or a client.  The batch's link events (:mod:`drivers.link`) are
              placed in device time where they fell among the rows: a lost link becomes an
              outage (``device_lost`` once the pipeline reaches it), CRC errors, clock
              warnings and CAN bus errors are queued for the protocol's fault rules.
``pipeline``  ring reader ``recorder``: stillness detector -> protocol verdicts, sample gaps
              and status-invalid samples -> protocol faults, device-time ticks -> protocol
              timeouts, then the samples inside the recording window -> the dataset's
              sample file.  Stillness and recording share one reader on purpose: the window
              is cut at exactly the device times of the protocol's transitions.
``live``      ring reader ``live``: decimated samples (~20 Hz), stillness countdown and
              counters -> the event hub.  It can fall behind or lose samples without
              touching acquisition or recording.

The protocol object is the only place the protocol is enforced; this module feeds it and
carries out what its transitions mean: open the sample file at ``plate_start``, seal it
(fsync + sha256, stored in the same transaction as the final transition) at a final state,
and on a simulated bench tell the simulated IMU to sit on the plate at "locked" (from
``armed``) and to run its next motion at "unlocked".
"""

from __future__ import annotations

import shutil
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchd.events import EventHub
from benchd.guards import crashpoint
from benchd.noise_run import dataset_kind, static_quality
from benchd.protocol import (
    ARMED,
    TERMINAL_STATES,
    DaemonStop,
    DatasetProtocol,
    DeviceLost,
    Faults,
    NotAllowed,
    Stillness,
    Tick,
    Transition,
)
from benchd.samplefile import SampleFileError, SampleWriter, read_samples, to_csv_bytes
from benchd.settings import Settings
from benchd.stillness import StillnessDetector
from benchd.storage import DatabaseGone, InvalidInput, StateConflict, Storage, db_error_kind
from drivers.base import DeviceError, Driver, DriverClosed
from drivers.frames import SAMPLE_DTYPE
from drivers.link import Batch, BusErrors, ClockWarning, CrcErrors, LinkLost, LinkRestored
from drivers.ringbuffer import RingBuffer
from drivers.sim_control import SimControl
from solver.earth import OMEGA_IE, STANDARD_G, Site


class RecordingError(Exception):
    """The sample file cannot be created or written (disk full); the API answers 507."""


class StorageUnavailable(Exception):
    """A storage write the protocol decided could not be made within its retry budget
    (database full, locked too long, deleted); the API answers 507 (full) or 503."""

    def __init__(self, message: str, kind: str) -> None:
        super().__init__(message)
        self.kind = kind


class BenchLocked(Exception):
    """The bench lock is held by a storage write that is being retried; an action waits
    for it a few seconds at most, then gets 503 (nothing changed)."""


class BenchBusy(Exception):
    """Another dataset is active on this bench (the API answers 409)."""

    def __init__(self, message: str, **info: Any) -> None:
        super().__init__(message)
        self.info = info


@dataclass
class _Active:
    id: int
    campaign_id: int
    plate: str
    kind: str
    rate_hz: float
    path: Path
    protocol: DatasetProtocol
    writer: SampleWriter | None = None
    last_seq: int | None = None
    pending_seal: Transition | None = None
    t_min: float = -np.inf  # simulated bench: first device time on the plate


@dataclass
class _LinkFaults:
    """Fault events of the link up to some device time, summed for one protocol report."""

    crc_errors: int = 0
    clock_drift_ppm: float | None = None  # the latest clock warning
    bus_errors: int = 0


class Bench:
    def __init__(
        self, settings: Settings, storage: Storage, hub: EventHub, driver: Driver | None = None
    ) -> None:
        self.settings = settings
        self.storage = storage
        self.hub = hub
        self.driver = driver  # opened in start() unless given (tests, benchmarks)
        self.url = settings.resolved_device_url
        self.kind: str | None = None  # sample kind, reported by the driver once open
        self.limits = settings.protocol_config()
        self.ring: RingBuffer | None = None
        self.connected = False
        self.device_error = ""
        self.samples = 0
        self.last_sample: np.ndarray | None = None
        self._lock = threading.RLock()  # serializes the protocol, the writer and storage
        self._active: _Active | None = None
        self._detector: StillnessDetector | None = None
        # Fault events of the link (CRC errors, clock warnings, bus errors) in device time.
        self._fault_queue: deque[tuple[float, CrcErrors | ClockWarning | BusErrors]] = deque()
        # Link outages in device time: samples before t_boundary belong before the outage.
        self._outages: deque[tuple[float, str]] = deque()
        self.storage_errors = 0
        self._processed_t = -np.inf
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.thread_errors: list[str] = []
        self._sim: SimControl | None = None
        self.sample_dir = settings.data_dir / "samples"
        # Final states decided while the database could not be written: dataset id ->
        # settle_dataset() arguments, stored as soon as the database accepts writes again.
        self._unsynced: dict[int, dict[str, Any]] = {}
        self.storage_failure = ""
        self._next_sync = 0.0

    # --- lifecycle ------------------------------------------------------------------------
    def start(self) -> None:
        """Start the acquisition thread; it opens the driver (retrying while the device is
        absent, so the API answers without hardware) and then the other threads."""
        t = threading.Thread(target=self._guard(self._acquire), name="benchd-acquire",
                             daemon=True)
        t.start()
        self._threads.append(t)

    def _open(self) -> bool:
        if self.driver is None:
            from drivers.registry import open_driver

            try:
                self.driver = open_driver(self.url)
            except Exception as err:  # absent device, bad URL: say so, keep serving
                self._link(False, f"cannot open {self.url}: {type(err).__name__}: {err}")
                return False
        drv = self.driver
        self._sim = drv if isinstance(drv, SimControl) else None
        self.kind = kind = drv.kind  # e.g. sim:// over CAN delivers increments
        rate = float(drv.rate_hz)
        self.ring = RingBuffer(max(1024, int(rate * self.settings.ring_seconds)))
        self._reader_rec = self.ring.reader("recorder")
        self._reader_live = self.ring.reader("live")
        with self._lock:
            if self._detector is None:
                self._detector = StillnessDetector(rate, kind, STANDARD_G, OMEGA_IE)
        self.connected = drv.connected
        self.device_error = ""
        self.hub.publish("device", {"connected": self.connected, "error": None})
        for name, fn in (("pipeline", self._pipeline), ("live", self._live)):
            t = threading.Thread(target=self._guard(fn), name=f"benchd-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        return True

    def stop(self) -> None:
        """Interrupt the active dataset (samples kept, sealed), stop threads, close driver."""
        self._stop.set()
        for t in self._threads:
            if t.name != "benchd-acquire":
                t.join(timeout=10)
        with self._lock:
            a = self._active
            if a is not None and not a.protocol.terminal:
                self._apply(a, a.protocol.handle(DaemonStop(detail="daemon stopped"),
                                                 time.time()))
        if self.driver is not None:
            self.driver.close()
        for t in self._threads:
            t.join(timeout=10)
        if self.ring is not None:
            self.ring.close()

    def _guard(self, fn: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                fn()
            except Exception:  # a dead thread must be visible: health, log, event
                msg = traceback.format_exc()
                self.thread_errors.append(msg)
                self.hub.publish("device", {"connected": self.connected, "error": msg[-500:]})
                traceback.print_exc()

        return run

    # --- queries --------------------------------------------------------------------------
    @property
    def sim(self) -> SimControl | None:
        """The simulated bench's control interface, when the device is ``sim://``."""
        return self._sim

    @property
    def active_dataset_id(self) -> int | None:
        a = self._active
        return a.id if a is not None and not a.protocol.terminal else None

    def _counters(self) -> dict[str, int]:
        return self.driver.counters.as_dict() if self.driver is not None else {}

    def stats(self) -> dict[str, Any]:
        ring_lost = {}
        if self.ring is not None:
            ring_lost = {n: r.lost_total for n, r in self.ring.readers.items()}
        return {
            "connected": self.connected,
            "samples": self.samples,
            "counters": self._counters(),
            "can": self.driver.message_counters() if self.driver is not None else None,
            "ring_lost": ring_lost,
            "rate_hz": self.driver.rate_hz if self.driver is not None else None,
        }

    def stillness(self) -> dict[str, Any] | None:
        d = self._detector
        return d.last.to_dict() if d is not None and d.last is not None else None

    def device_status(self) -> dict[str, Any]:
        drv = self.driver
        last = self.last_sample
        return {
            "url": self.url,
            "simulated": self.settings.simulated,
            "connected": self.connected,
            "error": self.device_error or None,
            "rate_hz": drv.rate_hz if drv is not None else None,
            "measured_rate_hz": drv.measured_rate_hz if drv is not None else None,
            "drift_ppm": drv.drift_ppm if drv is not None else None,
            "drift_flag": drv.drift_flag if drv is not None else None,
            "sample_kind": self.kind,
            "samples": self.samples,
            "counters": self._counters(),
            "ring_lost": self.stats()["ring_lost"],
            "stillness": self.stillness(),
            "last_sample": None if last is None else {
                "t_device": float(last["t_device"]), "gyro": last["gyro"].tolist(),
                "accel": last["accel"].tolist(), "temperature": float(last["temperature"]),
            },
            "thread_errors": len(self.thread_errors),
            "storage_errors": self.storage_errors,
            # Free space for samples and database: the page warns when ``low``; arming is
            # refused (507) when a dataset would not fit.
            "storage": self.storage_status(),
            # Message-level accounting of a CAN link (incomplete samples, error frames...).
            "can": drv.message_counters() if drv is not None else None,
        }

    def snapshot(self) -> dict[str, Any]:
        """The bench state for a newly connected page."""
        a = self._active
        return {
            "device": {"url": self.url, "connected": self.connected, "kind": self.kind,
                       "rate_hz": self.driver.rate_hz if self.driver is not None else None},
            "active": None if a is None else {"id": a.id, "campaign_id": a.campaign_id,
                                              **self._proto_view(a)},
        }

    @staticmethod
    def _proto_view(a: _Active) -> dict[str, Any]:
        snap = a.protocol.snapshot()
        snap.pop("transitions", None)
        return snap

    def dataset_view(self, dataset_id: int) -> dict[str, Any]:
        # No bench lock: a GET must answer even while the pipeline retries a storage write
        # under it (the protocol snapshot is read as it is at this instant).
        d = self.storage.get_dataset(dataset_id)
        d["kind"] = dataset_kind(d)
        a = self._active
        if a is not None and a.id == dataset_id:
            # Stored and in-memory numbering agree, except after a final state settled late
            # (one stored transition for several): at the stored state, memory's number wins.
            trs = a.protocol.transitions
            n = len(trs)  # append-only: trs[n - 1] stays the n-th whatever happens meanwhile
            if (trs[n - 1].to_state if n else ARMED) == d["state"]:
                d["transition_seq"] = n
            d["live"] = self._proto_view(a)
            d["n_samples"] = a.writer.n_samples if a.writer else d["n_samples"]
            d["next_action"] = a.protocol.next_action()
            d["allowed_actions"] = list(a.protocol.allowed_actions())
        else:
            d["next_action"] = ("Dataset complete" if d["state"] == "complete"
                                else f"Dataset {d['state']}: start a new dataset")
            d["allowed_actions"] = []
        pending = self._unsynced.get(dataset_id)
        if pending is not None:  # decided, not yet in the database: say so, show the truth
            d.update(state=pending["to_state"], reason=pending["reason"],
                     n_samples=pending["n_samples"], checksum=pending["checksum"])
            d["next_action"] = f"Dataset {pending['to_state']}: start a new dataset"
            d["allowed_actions"] = []
            d["transition_seq"] = pending["transition_seq"]  # above anything stored before
            d["stored"] = False
            d["storage_error"] = pending["error"]
        return d

    def sample_file(self, dataset_id: int) -> tuple[dict[str, Any], str | None]:
        """The dataset row and its sample file path (None when no samples were recorded);
        BenchBusy while it is still recording."""
        d = self.storage.get_dataset(dataset_id, with_transitions=False)
        path = d.get("sample_path")
        if not path or not Path(path).exists():
            return d, None
        a = self._active
        if a is not None and a.id == dataset_id and not a.protocol.terminal:
            raise BenchBusy(
                f"dataset {dataset_id} is still recording ({a.protocol.state}); its "
                "samples are available once it ends", state=a.protocol.state,
                allowed_actions=list(a.protocol.allowed_actions()))
        return d, path

    def dataset_csv(self, dataset_id: int) -> tuple[str, bytes | None]:
        d, path = self.sample_file(dataset_id)
        if path is None:
            return "no samples were recorded", None
        sf = read_samples(path)
        return f"ds{dataset_id:04d}.csv", to_csv_bytes(sf, f"ds{dataset_id:04d}", d["plate"])

    # --- disk -----------------------------------------------------------------------------
    def dataset_bytes(self, rate_hz: float) -> int:
        """The most a dataset can take on disk: the longest the protocol lets it run
        (rest, motion start, motion, rest) at ``rate_hz``, plus room for its rows."""
        lim = self.limits
        seconds = 2 * lim.rest_timeout_s + lim.motion_start_timeout_s + lim.max_motion_s
        return int(seconds * rate_hz * SAMPLE_DTYPE.itemsize) + (256 << 10)

    def storage_status(self) -> dict[str, Any]:
        """Free space where the samples and the SQLite database go; ``low`` below the
        configured threshold or when the next dataset would not fit."""
        drv = self.driver
        rate = float((drv.rate_hz if drv is not None else 0.0) or self.settings.sim_rate_hz)
        need = self.dataset_bytes(rate)
        try:
            du = shutil.disk_usage(self.settings.data_dir)
        except OSError as err:
            return {"free_bytes": None, "total_bytes": None, "dataset_bytes": need,
                    "low": True, "message": f"cannot read free space: {err}"}
        threshold = int(self.settings.min_free_mb * (1 << 20))
        low = du.free < max(threshold, need)
        msg = ""
        if du.free < need:
            msg = (f"only {du.free / 2**20:.1f} MiB free in {self.settings.data_dir}; a dataset "
                   f"needs up to {need / 2**20:.1f} MiB: free disk space before arming")
        elif low:
            msg = (f"disk space low: {du.free / 2**20:.1f} MiB free in "
                   f"{self.settings.data_dir} (warning below {threshold / 2**20:g} MiB)")
        if self.storage_failure:
            msg = (msg + "; " if msg else "") + self.storage_failure
        return {"free_bytes": int(du.free), "total_bytes": int(du.total),
                "dataset_bytes": need, "low": bool(low or self.storage_failure),
                "message": msg or None}

    def _locked(self) -> Any:
        """The bench lock for an action: waited for a few seconds at most (a storage write
        being retried under it must not pile up API threads)."""
        bench = self

        class _Guard:
            def __enter__(self) -> None:
                if not bench._lock.acquire(timeout=bench.settings.action_wait_s):
                    raise BenchLocked(
                        "the bench is busy storing a transition (database locked or full); "
                        "nothing was changed, try again")

            def __exit__(self, *exc: object) -> None:
                bench._lock.release()

        return _Guard()

    # --- technician -----------------------------------------------------------------------
    def arm(self, campaign_id: int, plate: str, actor: str, kind: str = "plate",
            duration_s: float | None = None) -> dict[str, Any]:
        """Arm a dataset on ``plate``: a plate-to-plate dataset, or (``kind="static"``) a
        static noise run until "stop" or ``duration_s`` device seconds."""
        proto = DatasetProtocol(plate, self.limits, kind, duration_s)  # ValueError: 422
        camp = self.storage.get_campaign(campaign_id)
        with self._locked():
            a = self._active
            if a is not None and not a.protocol.terminal:
                raise BenchBusy(
                    f"dataset {a.id} is active in state {a.protocol.state!r} on this bench; "
                    "finish or abort it first",
                    state=a.protocol.state, active_dataset=a.id,
                    allowed_actions=list(a.protocol.allowed_actions()))
            if self.driver is None or self.ring is None:
                raise BenchBusy(f"no device is open ({self.device_error or self.url}); "
                                "connect the IMU first", state="no_device")
            rate = float(self.driver.rate_hz)
            if abs(camp["sample_rate_hz"] - rate) > 1e-9 * rate:
                raise BenchBusy(
                    f"campaign {campaign_id} is for {camp['sample_rate_hz']:g} Hz samples but "
                    f"the device delivers {rate:g} Hz; create a campaign for this device",
                    state="device_mismatch")
            if camp["sample_kind"] != self.kind:
                raise BenchBusy(
                    f"campaign {campaign_id} is for {camp['sample_kind']!r} samples but the "
                    f"device delivers {self.kind!r}", state="device_mismatch")
            self._check_sim_plate(plate)
            problem = self.storage.database_problem()
            if problem:
                raise DatabaseGone(problem)
            disk = self.storage_status()
            if disk["free_bytes"] is not None and disk["free_bytes"] < disk["dataset_bytes"]:
                raise RecordingError(disk["message"])
            d = self.storage.create_dataset(campaign_id, plate, actor=actor)
            path = self.sample_dir / f"campaign{campaign_id}" / f"ds{d['id']:04d}.bsmp"
            if path.exists():
                # A file of that name belongs to another dataset (the database was restored
                # from an older backup): never touch it, record under a unique name.
                path = path.with_name(f"ds{d['id']:04d}-{time.time_ns():x}.bsmp")
            self.storage.set_sample_path(d["id"], str(path))
            if kind != "plate":  # the kind travels in the row's quality (no schema change)
                self.storage.update_dataset_state(
                    d["id"], "armed", quality=static_quality(duration_s), actor=actor)
            self._active = _Active(d["id"], campaign_id, plate, camp["sample_kind"], rate,
                                   path, proto)
            site = Site(**camp["site"])
            self._detector = StillnessDetector.for_site(site, rate, self._active.kind)
            self._publish_dataset(self._active)
        return self.dataset_view(d["id"])

    def _check_sim_plate(self, plate: str) -> None:
        """A simulated IMU can only sit on plates it knows: refuse others at arm time (422),
        before anything is stored, instead of failing at "locked" halfway through a
        transition (memory and storage would then disagree)."""
        if self._sim is None:
            return
        known = self._sim.plates
        if plate not in known:
            raise InvalidInput(
                f"plate: the simulated IMU has no plate {plate!r}; its plates are "
                f"{sorted(known)}")

    def action(self, dataset_id: int, action: str, actor: str) -> dict[str, Any]:
        with self._locked():
            a = self._active
            if a is None or a.id != dataset_id:
                d = self.storage.get_dataset(dataset_id, with_transitions=False)  # 404
                raise NotAllowed(d["state"], action, ())
            if (action == "locked" and a.protocol.state == ARMED and self._sim is not None
                    and bool(getattr(self._sim, "moving", False))):
                # The simulated IMU cannot be put on the plate while its last motion runs
                # on (a dataset that ended mid-motion): refuse before anything changes.
                raise BenchBusy(
                    "the simulated IMU is still moving (the motion of the last dataset runs "
                    "on); lock once it has stopped", state=a.protocol.state,
                    allowed_actions=list(a.protocol.allowed_actions()))
            if action == "locked" and a.protocol.state == ARMED and a.writer is None:
                a.writer = self._open_writer(a)  # may raise RecordingError: nothing changed
            trs = a.protocol.action(action, time.time(), actor)  # NotAllowed -> 409
            self._apply(a, trs)
        pending = self._unsynced.get(dataset_id)
        if pending is not None:  # the action's transition could not be stored
            raise StorageUnavailable(
                f"dataset {dataset_id} ended {pending['to_state']}: {pending['reason']}; "
                f"it is not stored yet ({pending['error']})",
                "full" if "full" in pending["error"] else "other")
        return self.dataset_view(dataset_id)

    # --- transitions ----------------------------------------------------------------------
    def _apply(self, a: _Active, trs: list[Transition], defer_seal: bool = False) -> None:
        """Carry out what the protocol decided (called with the lock held).  The pipeline
        defers sealing until it has written the batch's samples up to the end time."""
        for tr in trs:
            if tr.from_state == ARMED and tr.to_state not in TERMINAL_STATES:
                if a.writer is None:
                    a.writer = self._open_writer(a)
                if self._sim is not None:
                    # The simulated IMU generates ahead of what the pipeline has processed:
                    # samples before this device time are still off the plate.
                    self._sim.sit(a.plate)
                    a.t_min = self._sim.generated_until()
            if tr.to_state == "motion" and self._sim is not None:
                self._sim.start_motion(self._planned_motion(a))
                a.protocol.motion_starts_at(self._sim.generated_until())
            self.hub.publish("transition", {"dataset_id": a.id, **tr.to_dict()})
            if tr.to_state in TERMINAL_STATES and a.writer is not None:
                if defer_seal:
                    a.pending_seal = tr
                else:
                    self._seal(a, tr)
                continue
            try:
                self._store(self.storage.record_transition, a.id, tr,
                            counts=dict(a.protocol.counts))
            except StorageUnavailable as err:
                self._storage_failed(a, err)
                break
        if trs:
            self._publish_dataset(a)

    def _planned_motion(self, a: _Active) -> Any:
        """The campaign plan's motion for this dataset (simulated bench), else None."""
        from benchd.plan_progress import campaign_plan, planned_motion

        cache = self.__dict__.setdefault("_plan_cache", {})  # a campaign's plan never changes
        try:
            if a.campaign_id not in cache:
                cache[a.campaign_id] = campaign_plan(self.storage.get_campaign(a.campaign_id))
            plan = cache[a.campaign_id]
            return None if plan is None else planned_motion(
                plan, self.storage.list_datasets(a.campaign_id), a.id)
        except Exception:  # noqa: BLE001 - the simulator then runs its own plan's motion
            return None

    def _storage_failed(self, a: _Active, err: StorageUnavailable) -> None:
        """A transition could not be stored: the dataset ends ``interrupted`` (in memory at
        once, in the database as soon as it accepts writes), its file sealed with what was
        written.  Nothing waits any longer under the bench lock."""
        p = a.protocol
        if not p.terminal:
            for tr in p.handle(DaemonStop(detail=f"recording stopped: {err}"), time.time()):
                self.hub.publish("transition", {"dataset_id": a.id, **tr.to_dict()})
        final = p.transitions[-1]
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
        self._defer_store(a, final, checksum, n, err)

    def _defer_store(self, a: _Active, tr: Transition, checksum: str | None, n: int,
                     err: StorageUnavailable) -> None:
        self.storage_failure = f"dataset {a.id} ended but is not stored yet: {err}"
        self._unsynced[a.id] = {
            "to_state": tr.to_state, "reason": tr.reason, "device_t": tr.device_t,
            "checksum": checksum, "n_samples": n, "counts": dict(a.protocol.counts),
            "error": str(err), "transition_seq": len(a.protocol.transitions)}
        self.hub.publish("device", {"connected": self.connected, "error": self.storage_failure})

    def _sync_unsynced(self) -> None:
        """Store the final states decided while the database could not be written (called
        by the pipeline when idle, without the bench lock)."""
        from sqlalchemy.exc import OperationalError

        for did, pending in list(self._unsynced.items()):
            kw = {k: v for k, v in pending.items() if k not in ("error", "transition_seq")}
            try:
                self.storage.settle_dataset(did, **kw)
            except (OperationalError, DatabaseGone):
                return  # still full or locked: try again later
            del self._unsynced[did]
        if not self._unsynced:
            self.storage_failure = ""

    def _open_writer(self, a: _Active) -> SampleWriter:
        try:
            return SampleWriter(a.path, {
                "sample_kind": a.kind, "sample_rate_hz": a.rate_hz, "dataset_id": a.id,
                "campaign_id": a.campaign_id, "plate": a.plate,
                "dataset_kind": a.protocol.kind, "duration_s": a.protocol.duration_s})
        except (OSError, SampleFileError) as err:  # disk full, read-only: refuse first
            try:
                if isinstance(err, OSError):
                    a.path.unlink()
            except OSError:
                pass  # never created
            why = getattr(err, "strerror", None) or str(err)
            raise RecordingError(
                f"cannot create the sample file {a.path}: {why}; "
                "free disk space, then lock again") from None

    def _store(self, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        """A storage write the protocol has already decided.  Retried while the database is
        locked by another process (up to ``store_retry_s``) so memory and storage agree;
        a full disk gets a couple of seconds; then StorageUnavailable: the caller ends the
        dataset and stores the outcome later.  Never waits forever under the bench lock; the
        acquisition thread is not involved and keeps filling the ring meanwhile."""
        from sqlalchemy.exc import OperationalError

        deadline: float | None = None
        while True:
            try:
                return fn(*args, **kw)
            except DatabaseGone as err:
                self.storage_errors += 1
                raise StorageUnavailable(str(err), "gone") from None
            except StateConflict as err:
                # The stored state is not the one memory holds (a transition was lost):
                # never kill the pipeline over it; the outcome is settled from what is stored.
                self.storage_errors += 1
                raise StorageUnavailable(f"storage out of step: {err}", "conflict") from None
            except OperationalError as err:
                self.storage_errors += 1
                kind = db_error_kind(err)
                detail = str(err.orig or err)[:200]
                now = time.monotonic()
                if deadline is None:
                    budget = self.settings.store_retry_s
                    deadline = now + (budget if kind == "locked" else min(budget, 2.0))
                msg = f"database write failed, retrying: {detail}"
                self.hub.publish("device", {"connected": self.connected, "error": msg})
                if now >= deadline or self._stop.wait(0.5):
                    raise StorageUnavailable(
                        f"cannot store to the database ({detail})", kind) from None

    def _seal(self, a: _Active, tr: Transition) -> None:
        assert a.writer is not None
        try:
            info = a.writer.seal()
        except OSError as err:  # fsync failed (disk full on some filesystems)
            a.pending_seal = None
            self._defer_store(a, tr, None, a.writer.n_samples, StorageUnavailable(
                f"cannot seal the sample file ({err.strerror or err})", "full"))
            return
        a.pending_seal = None
        crashpoint("seal")  # the file is fsync'd and closed, the database not yet written
        try:
            self._store(self.storage.seal_dataset, a.id, info.sha256, info.n_samples,
                        transition=tr, counts=dict(a.protocol.counts))
        except StorageUnavailable as err:
            self._defer_store(a, tr, info.sha256, info.n_samples, err)
        self._publish_dataset(a)

    def _publish_dataset(self, a: _Active) -> None:
        self.hub.publish("dataset", {"id": a.id, "campaign_id": a.campaign_id,
                                     "n_samples": a.writer.n_samples if a.writer else 0,
                                     **self._proto_view(a)})

    # --- threads --------------------------------------------------------------------------
    def _acquire(self) -> None:
        while not self._open():
            if self._stop.wait(2.0):
                return
        drv, ring = self.driver, self.ring
        assert drv is not None and ring is not None
        while not self._stop.is_set():
            try:
                batch = drv.read(timeout=0.2)
            except DriverClosed:
                return
            except DeviceError as err:  # the driver gave up on the link (no reconnect)
                if self.connected:
                    self._link(False, f"{type(err).__name__}: {err}")
                time.sleep(0.2)
                continue
            self._take(batch, ring)

    def _take(self, batch: Batch, ring: RingBuffer) -> None:
        """Rows into the ring; each link event at the device time where it fell: after the
        last row before it."""
        for piece in batch.pieces():
            if isinstance(piece, np.ndarray):
                ring.write(piece)
                self.samples += int(piece.size)
                self.last_sample = piece[-1]
                continue
            last = self.last_sample
            t = -np.inf if last is None else float(last["t_device"])
            match piece:
                case LinkLost(reason=reason):
                    self._link(False, reason)
                case LinkRestored():
                    self._link(True, "")
                case CrcErrors() | ClockWarning() | BusErrors():
                    self._fault_queue.append((t, piece))

    def _link(self, up: bool, error: str) -> None:
        self.connected, self.device_error = up, error
        self.hub.publish("device", {"connected": up, "error": error or None})
        if not up and self.ring is not None:
            # In band: the dataset ends after the last sample acquired before the outage,
            # once the pipeline has recorded it (not at whatever it had processed so far).
            last = self.last_sample
            t_b = -np.inf if last is None else float(last["t_device"]) + 1e-9
            self._outages.append((t_b, f"device lost: {error}"))

    def _device_lost(self, detail: str) -> None:
        with self._lock:
            a = self._active
            if a is not None and not a.protocol.terminal:
                self._apply(a, a.protocol.handle(DeviceLost(detail=detail), time.time()))

    def _pipeline(self) -> None:
        reader = self._reader_rec
        while not self._stop.is_set():
            if self._unsynced and time.monotonic() >= self._next_sync:
                self._next_sync = time.monotonic() + 2.0
                self._sync_unsynced()
            if not reader.wait(timeout=0.2):
                # Nothing unread: outages after the last processed sample take effect now.
                while self._outages and self._outages[0][0] <= self._processed_t + 1e-6:
                    self._device_lost(self._outages.popleft()[1])
                continue
            batch, lost = reader.read()
            while batch.size and self._outages:
                t_b, detail = self._outages[0]
                t = batch["t_device"]
                if t[-1] < t_b:
                    break
                k = int(np.searchsorted(t, t_b, "left"))  # rows before the outage
                if k:
                    self._process(batch[:k], lost)
                    lost = 0
                self._outages.popleft()
                self._device_lost(detail)
                batch = batch[k:]
            if batch.size:
                self._process(batch, lost)

    def _process(self, batch: np.ndarray, lost: int) -> None:
        self._processed_t = float(batch["t_device"][-1])
        with self._lock:
            det = self._detector
            verdicts = det.feed(batch) if det is not None else []
            a = self._active
            t_end = float(batch["t_device"][-1])
            if a is None or a.protocol.terminal:
                self._take_faults(np.inf, t_end)  # link faults while idle belong to no dataset
                return
            p, now = a.protocol, time.time()
            # Device time must not go back: verdicts (window ends inside this batch) first,
            # then faults and the tick at the batch end.
            for v in verdicts:
                if p.terminal:
                    break
                t = v.t if p.device_t is None else max(v.t, p.device_t)
                self._apply(a, p.handle(Stillness(t, v.still, v.still_for), now), True)
            if p.recording:
                seq = batch["seq"]
                gaps = int(np.count_nonzero(np.diff(seq) != 1))
                if a.last_seq is not None and seq[0] != a.last_seq + 1:
                    gaps += 1
                gaps += 1 if lost else 0  # the recorder lost samples: a gap in the file
                invalid = int(np.count_nonzero(~batch["valid"]))
                lf = self._take_faults(p.t_record_start, t_end)
                # Clock warnings come from real-time devices only (the driver knows).
                drift = lf.clock_drift_ppm
                if drift is not None and abs(drift) <= self.limits.max_clock_drift_ppm:
                    drift = None  # within the limit: nothing to report
                if gaps or invalid or lf.crc_errors or lf.bus_errors or drift is not None:
                    self._apply(a, p.handle(Faults(
                        t_end, gaps, lf.crc_errors, invalid, drift, lf.bus_errors), now), True)
            elif not p.terminal:
                self._take_faults(np.inf, t_end)  # faults before "locked" do not count
            if not p.terminal:
                self._apply(a, p.handle(Tick(t_end), now), True)
            self._record(a, batch)
            if a.pending_seal is not None:
                self._seal(a, a.pending_seal)

    def _take_faults(self, t_from: float | None, t_end: float) -> _LinkFaults:
        """Link fault events the acquisition placed at device times up to ``t_end``, summing
        those after ``t_from`` (the recording start); earlier ones are dropped (they happened
        while idle or armed, even when "locked" came before the pipeline saw them)."""
        out = _LinkFaults()
        lo = -np.inf if t_from is None else t_from
        while self._fault_queue and self._fault_queue[0][0] <= t_end:
            t, ev = self._fault_queue.popleft()
            if t <= lo:
                continue
            match ev:
                case CrcErrors(count=n):
                    out.crc_errors += n
                case ClockWarning(drift_ppm=d):
                    out.clock_drift_ppm = d
                case BusErrors(counts=counts):
                    # A bus-off is an outage (its LinkLost follows), not a fault count.
                    out.bus_errors += sum(n for k, n in counts.items() if k != "bus_off")
        return out

    def _record(self, a: _Active, batch: np.ndarray) -> None:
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
                why = getattr(err, "strerror", None) or str(err)
                self._apply(a, p.handle(DaemonStop(
                    detail=f"recording stopped: cannot write the sample file ({why})"),
                    time.time()), True)
                return
            a.last_seq = int(rows["seq"][-1])

    def _live(self) -> None:
        reader = self._reader_live
        period = 1.0 / self.settings.live_rate_hz
        next_counters = 0.0
        while not self._stop.is_set():
            time.sleep(period)
            batch, lost = reader.read()
            if batch.size:
                last = batch[-1]
                self.hub.publish("sample", {
                    "t_device": float(last["t_device"]), "t_host": float(last["t_host"]),
                    "n": int(batch.size), "gyro": last["gyro"].tolist(),
                    "accel": last["accel"].tolist(),
                    "gyro_mean": batch["gyro"].mean(axis=0).tolist(),
                    "accel_mean": batch["accel"].mean(axis=0).tolist(),
                    "temperature": float(last["temperature"]),
                })
            a = self._active
            if a is not None and not a.protocol.terminal:
                p = a.protocol
                self.hub.publish("stillness", {
                    "dataset_id": a.id, "state": p.state, "still": p.still,
                    "rest_elapsed_s": p.rest_elapsed(), "rest_remaining_s": p.rest_remaining(),
                    "min_rest_s": p.config.min_rest_s, "next_action": p.next_action(),
                    "detector": self.stillness(),
                })
            now = time.monotonic()
            if now >= next_counters:
                next_counters = now + 1.0
                self.hub.publish("counters", {**self.stats(), "live_lost": lost})
