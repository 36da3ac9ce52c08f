"""``Bench``: the stages wired together, their lifecycle, and the technician's two actions.

Everything else is delegated: queries to :class:`~benchd.bench.views.Views`, the dataset's
protocol to :class:`~benchd.bench.recorder.Recorder`.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

from benchd.bench.acquire import Acquisition
from benchd.bench.errors import BenchBusy, RecordingError, StorageUnavailable
from benchd.bench.handoff import LinkState
from benchd.bench.live import HubPublisher, Live
from benchd.bench.persist import Persistence
from benchd.bench.recorder import Recorder
from benchd.bench.views import Views
from benchd.events import EventHub
from benchd.protocol import DatasetProtocol
from benchd.settings import Settings
from benchd.storage import DatabaseGone, Storage
from drivers.base import Driver
from drivers.ringbuffer import RingBuffer
from drivers.sim.control import SimControl


class Bench:
    def __init__(
        self, settings: Settings, storage: Storage, hub: EventHub, driver: Driver | None = None
    ) -> None:
        self.settings, self.storage, self.hub = settings, storage, hub
        self.limits = settings.protocol_config()
        self.thread_errors: list[str] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._link = LinkState()
        self._publisher = HubPublisher(hub, self._link)
        # driver: opened by the acquire thread unless given (tests, benchmarks)
        self.acquisition = Acquisition(settings, self._publisher, self._link, self._stop,
                                       self._opened, driver)
        self.persistence = Persistence(settings, storage, self._publisher, self._stop)
        self.recorder = Recorder(settings, storage, self.limits, self.persistence,
                                 self._publisher, self._stop)
        self.views = Views(settings, storage, self.limits, self.acquisition, self.recorder,
                           self.persistence, self.thread_errors)
        # The API's queries.
        self.stats, self.device_status = self.views.stats, self.views.device_status
        self.snapshot, self.dataset_view = self.views.snapshot, self.views.dataset_view
        self.sample_file, self.dataset_csv = self.views.sample_file, self.views.dataset_csv
        self.storage_status = self.views.storage_status
        self.dataset_bytes = self.views.dataset_bytes
        self.stillness = self.recorder.stillness

    # --- lifecycle ------------------------------------------------------------------------
    def start(self) -> None:
        """Start the acquisition thread; it opens the driver (retrying while the device is
        absent, so the API answers without hardware) and then the other threads."""
        self._thread("acquire", self.acquisition.run)

    def _opened(self) -> None:
        """The driver is open (called by the acquire thread): start the readers' threads."""
        acq = self.acquisition
        assert acq.driver is not None and acq.feed is not None and acq.live_reader is not None
        self.recorder.device_opened(float(acq.driver.rate_hz), acq.driver.sample_kind, acq.sim)
        feed = acq.feed
        self._thread("pipeline", lambda: self.recorder.run(feed))
        live = Live(self.hub, acq.live_reader, self.settings.live_rate_hz, self._stop,
                    self.recorder.snapshot, self.recorder.stillness, self.views.stats)
        self._thread("live", live.run)

    def stop(self) -> None:
        """Interrupt the active dataset (samples kept, sealed), stop threads, close driver."""
        self._stop.set()
        for t in self._threads:
            if t.name != "benchd-acquire":
                t.join(timeout=10)
        self.recorder.stop_dataset()
        self.acquisition.close_driver()
        for t in self._threads:
            t.join(timeout=10)
        self.acquisition.close_ring()

    def _thread(self, name: str, fn: Callable[[], None]) -> None:
        def run() -> None:
            try:
                fn()
            except Exception:  # a dead thread must be visible: health, log, event
                msg = traceback.format_exc()
                self.thread_errors.append(msg)
                self._publisher.device(msg[-500:])
                traceback.print_exc()

        t = threading.Thread(target=run, name=f"benchd-{name}", daemon=True)
        t.start()
        self._threads.append(t)

    # --- state the API and tests read ------------------------------------------------------
    @property
    def driver(self) -> Driver | None:
        return self.acquisition.driver

    @property
    def sim(self) -> SimControl | None:
        """The simulated bench's control interface, when the device is ``sim://``."""
        return self.acquisition.sim

    @property
    def ring(self) -> RingBuffer | None:
        return self.acquisition.ring

    @property
    def url(self) -> str:
        return self.acquisition.url

    @property
    def sample_kind(self) -> str | None:
        return self.acquisition.sample_kind

    @property
    def connected(self) -> bool:
        return self._link.connected

    @property
    def device_error(self) -> str:
        return self._link.error

    @property
    def samples(self) -> int:
        return self.acquisition.samples

    @property
    def last_sample(self) -> np.ndarray | None:
        return self.acquisition.last_sample

    @property
    def storage_errors(self) -> int:
        return self.persistence.errors

    @property
    def storage_failure(self) -> str:
        return self.persistence.failure

    @property
    def active_dataset_id(self) -> int | None:
        a = self.recorder.snapshot()
        return a.id if a is not None and not a.terminal else None

    # --- technician -----------------------------------------------------------------------
    def arm(self, campaign_id: int, plate: str, actor: str, dataset_kind: str = "plate",
            duration_s: float | None = None) -> dict[str, Any]:
        """Arm a dataset on ``plate``: a plate-to-plate dataset, or (``dataset_kind="static"``) a
        static noise run until "stop" or ``duration_s`` device seconds."""
        proto = DatasetProtocol(plate, self.limits, dataset_kind, duration_s)  # ValueError: 422
        camp = self.storage.get_campaign(campaign_id)
        with self.recorder.exclusive():
            self.recorder.refuse_if_active()
            drv = self.driver
            if drv is None or self.ring is None:
                raise BenchBusy(f"no device is open ({self.device_error or self.url}); "
                                "connect the IMU first", state="no_device")
            rate = float(drv.rate_hz)
            if abs(camp.sample_rate_hz - rate) > 1e-9 * rate:
                raise BenchBusy(
                    f"campaign {campaign_id} is for {camp.sample_rate_hz:g} Hz samples but "
                    f"the device delivers {rate:g} Hz; create a campaign for this device",
                    state="device_mismatch")
            if camp.sample_kind != self.sample_kind:
                raise BenchBusy(
                    f"campaign {campaign_id} is for {camp.sample_kind!r} samples but the "
                    f"device delivers {self.sample_kind!r}", state="device_mismatch")
            self.recorder.check_plate(plate)
            problem = self.storage.database_problem()
            if problem:
                raise DatabaseGone(problem)
            disk = self.storage_status()
            if disk["free_bytes"] is not None and disk["free_bytes"] < disk["dataset_bytes"]:
                raise RecordingError(disk["message"])
            did = self.recorder.arm(campaign_id, camp, proto, rate, actor, duration_s)
        return self.dataset_view(did)

    def action(self, dataset_id: int, action: str, actor: str) -> dict[str, Any]:
        with self.recorder.exclusive():
            self.recorder.act(dataset_id, action, actor)
        pending = self.persistence.pending(dataset_id)
        if pending is not None:  # the action's transition could not be stored
            raise StorageUnavailable(
                f"dataset {dataset_id} ended {pending.to_state}: {pending.reason}; "
                f"it is not stored yet ({pending.error})",
                "full" if "full" in pending.error else "other")
        return self.dataset_view(dataset_id)
