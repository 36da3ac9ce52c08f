"""Live publishing: the bench's events to the :class:`~benchd.events.EventHub`.

:class:`HubPublisher` is the publisher the other stages are given (device, transition and
dataset events).  The ``live`` thread (:class:`Live`, ring reader ``live``) publishes
decimated samples (~20 Hz), the stillness countdown of the active dataset and the counters;
it can fall behind or lose samples without touching acquisition or recording.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from benchd.bench.handoff import DatasetSnapshot, LinkState
from benchd.events import EventHub
from benchd.protocol import Transition
from drivers.ringbuffer import Reader


class HubPublisher:
    """:class:`benchd.bench.handoff.Publisher` on the event hub."""

    def __init__(self, hub: EventHub, link: LinkState) -> None:
        self.hub = hub
        self._link = link

    def device(self, error: str | None) -> None:
        self.hub.publish("device", {"connected": self._link.connected, "error": error})

    def transition(self, dataset_id: int, tr: Transition) -> None:
        self.hub.publish("transition", {"dataset_id": dataset_id, **tr.to_dict()})

    def dataset(self, snap: DatasetSnapshot) -> None:
        self.hub.publish("dataset", {"id": snap.id, "campaign_id": snap.campaign_id,
                                     "n_samples": snap.n_samples or 0, **snap.protocol})


class Live:
    """The live thread's loop; it reads the other stages only through the callables it is
    given (snapshots, never their state)."""

    def __init__(self, hub: EventHub, reader: Reader, rate_hz: float, stop: threading.Event,
                 dataset: Callable[[], DatasetSnapshot | None],
                 detector: Callable[[], dict[str, Any] | None],
                 stats: Callable[[], dict[str, Any]]) -> None:
        self.hub = hub
        self._reader = reader
        self._period = 1.0 / rate_hz
        self._stop = stop
        self._dataset, self._detector, self._stats = dataset, detector, stats

    def run(self) -> None:
        next_counters = 0.0
        while not self._stop.is_set():
            time.sleep(self._period)
            batch, lost = self._reader.read()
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
            a = self._dataset()
            if a is not None and not a.terminal:
                self.hub.publish("stillness", {
                    "dataset_id": a.id, "state": a.state, "still": a.still,
                    "rest_elapsed_s": a.rest_elapsed_s, "rest_remaining_s": a.rest_remaining_s,
                    "min_rest_s": a.min_rest_s, "next_action": a.next_action,
                    "detector": self._detector(),
                })
            now = time.monotonic()
            if now >= next_counters:
                next_counters = now + 1.0
                self.hub.publish("counters", {**self._stats(), "live_lost": lost})
