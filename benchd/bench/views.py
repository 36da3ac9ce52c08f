"""What the API reads of the bench: device status, counters, a dataset, free space.

Views read snapshots and public state of the stages (the recorder's
:class:`~benchd.bench.handoff.DatasetSnapshot`, persistence's deferred outcomes, the
acquisition's link state and counters), never another stage's privates, and never take the
bench lock: a GET answers even while the recorder retries a storage write under it.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from benchd.bench.acquire import Acquisition
from benchd.bench.errors import BenchBusy
from benchd.bench.persist import Persistence
from benchd.bench.recorder import Recorder
from benchd.noise_run import dataset_kind
from benchd.protocol import ProtocolConfig
from benchd.samplefile import read_samples, to_csv_bytes
from benchd.settings import Settings
from benchd.storage import Storage
from benchd.stores.rows import DatasetRow
from drivers.frames import SAMPLE_DTYPE


class Views:
    def __init__(self, settings: Settings, storage: Storage, limits: ProtocolConfig,
                 acq: Acquisition, recorder: Recorder, persist: Persistence,
                 thread_errors: list[str]) -> None:
        self.settings, self.storage, self.limits = settings, storage, limits
        self._acq, self._rec, self._persist = acq, recorder, persist
        self._thread_errors = thread_errors

    # --- the device -----------------------------------------------------------------------
    def _counters(self) -> dict[str, int]:
        drv = self._acq.driver
        return drv.counters.as_dict() if drv is not None else {}

    def stats(self) -> dict[str, Any]:
        acq, drv = self._acq, self._acq.driver
        ring_lost = {}
        if acq.ring is not None:
            ring_lost = {n: r.lost_total for n, r in acq.ring.readers.items()}
        return {
            "connected": acq.link.connected,
            "samples": acq.samples,
            "counters": self._counters(),
            "can": drv.message_counters() if drv is not None else None,
            "ring_lost": ring_lost,
            "rate_hz": drv.rate_hz if drv is not None else None,
        }

    def device_status(self) -> dict[str, Any]:
        acq = self._acq
        drv, last = acq.driver, acq.last_sample
        return {
            "url": acq.url,
            "simulated": self.settings.simulated,
            "connected": acq.link.connected,
            "error": acq.link.error or None,
            "rate_hz": drv.rate_hz if drv is not None else None,
            "measured_rate_hz": drv.measured_rate_hz if drv is not None else None,
            "drift_ppm": drv.drift_ppm if drv is not None else None,
            "drift_flag": drv.drift_flag if drv is not None else None,
            "sample_kind": acq.sample_kind,
            "samples": acq.samples,
            "counters": self._counters(),
            "ring_lost": self.stats()["ring_lost"],
            "stillness": self._rec.stillness(),
            "last_sample": None if last is None else {
                "t_device": float(last["t_device"]), "gyro": last["gyro"].tolist(),
                "accel": last["accel"].tolist(), "temperature": float(last["temperature"]),
            },
            "thread_errors": len(self._thread_errors),
            "storage_errors": self._persist.errors,
            # Free space for samples and database: the page warns when ``low``; arming is
            # refused (507) when a dataset would not fit.
            "storage": self.storage_status(),
            # Message-level accounting of a CAN link (incomplete samples, error frames...).
            "can": drv.message_counters() if drv is not None else None,
        }

    def snapshot(self) -> dict[str, Any]:
        """The bench state for a newly connected page."""
        acq, drv, a = self._acq, self._acq.driver, self._rec.snapshot()
        return {
            "device": {"url": acq.url, "connected": acq.link.connected, "kind": acq.sample_kind,
                       "rate_hz": drv.rate_hz if drv is not None else None},
            "active": None if a is None else {"id": a.id, "campaign_id": a.campaign_id,
                                              **a.protocol},
        }

    # --- datasets -------------------------------------------------------------------------
    def dataset_view(self, dataset_id: int) -> dict[str, Any]:
        d = self.storage.get_dataset(dataset_id).model_dump()  # the row, extended below
        d["kind"] = dataset_kind(d)
        a = self._rec.snapshot()
        if a is not None and a.id == dataset_id:
            # Stored and in-memory numbering agree, except after a final state settled late
            # (one stored transition for several): at the stored state, memory's number wins.
            if a.protocol["state"] == d["state"]:
                d["transition_seq"] = a.protocol["transition_seq"]
            d["live"] = a.protocol
            d["n_samples"] = a.n_samples if a.n_samples is not None else d["n_samples"]
            d["next_action"] = a.next_action
            d["allowed_actions"] = list(a.allowed_actions)
        else:
            d["next_action"] = ("Dataset complete" if d["state"] == "complete"
                                else f"Dataset {d['state']}: start a new dataset")
            d["allowed_actions"] = []
        pending = self._persist.pending(dataset_id)
        if pending is not None:  # decided, not yet in the database: say so, show the truth
            d.update(state=pending.to_state, reason=pending.reason,
                     n_samples=pending.n_samples, checksum=pending.checksum)
            d["next_action"] = f"Dataset {pending.to_state}: start a new dataset"
            d["allowed_actions"] = []
            d["transition_seq"] = pending.transition_seq  # above anything stored before
            d["stored"] = False
            d["storage_error"] = pending.error
        return d

    def sample_file(self, dataset_id: int) -> tuple[DatasetRow, str | None]:
        """The dataset row and its sample file path (None when no samples were recorded);
        BenchBusy while it is still recording."""
        d = self.storage.get_dataset(dataset_id, with_transitions=False)
        path = d.sample_path
        if not path or not Path(path).exists():
            return d, None
        a = self._rec.snapshot()
        if a is not None and a.id == dataset_id and not a.terminal:
            raise BenchBusy(
                f"dataset {dataset_id} is still recording ({a.state}); its "
                "samples are available once it ends", state=a.state,
                allowed_actions=list(a.allowed_actions))
        return d, path

    def dataset_csv(self, dataset_id: int) -> tuple[str, bytes | None]:
        d, path = self.sample_file(dataset_id)
        if path is None:
            return "no samples were recorded", None
        sf = read_samples(path)
        return f"ds{dataset_id:04d}.csv", to_csv_bytes(sf, f"ds{dataset_id:04d}", d.plate)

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
        drv = self._acq.driver
        rate = float((drv.rate_hz if drv is not None else 0.0) or self.settings.sim_rate_hz)
        need = self.dataset_bytes(rate)
        data_dir = self.settings.data_dir
        try:
            du = shutil.disk_usage(data_dir)
        except OSError as err:
            return {"free_bytes": None, "total_bytes": None, "dataset_bytes": need,
                    "low": True, "message": f"cannot read free space: {err}"}
        threshold = int(self.settings.min_free_mb * (1 << 20))
        low = du.free < max(threshold, need)
        msg = ""
        if du.free < need:
            msg = (f"only {du.free / 2**20:.1f} MiB free in {data_dir}; a dataset "
                   f"needs up to {need / 2**20:.1f} MiB: free disk space before arming")
        elif low:
            msg = (f"disk space low: {du.free / 2**20:.1f} MiB free in "
                   f"{data_dir} (warning below {threshold / 2**20:g} MiB)")
        failure = self._persist.failure
        if failure:
            msg = (msg + "; " if msg else "") + failure
        return {"free_bytes": int(du.free), "total_bytes": int(du.total),
                "dataset_bytes": need, "low": bool(low or failure),
                "message": msg or None}
