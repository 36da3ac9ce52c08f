"""The bench: the driver, the ring buffer, its readers and the protocol, as stages.

Shaped like OpenHTF's executor / phase / record split: each stage owns one job and its
thread, and the stages talk one way, through the small typed values of
:mod:`benchd.bench.handoff`, never through each other's private state::

    driver.read() -> Batch(rows, link events)
        |
    acquire.py   Acquisition (thread ``acquire``): rows -> RingBuffer; link events -> LinkLog
        |        in device time (outages; CRC errors, clock warnings, bus errors, sample gaps)
        |  Feed.next() -> [Rows(rows, ring_lost, faults) | Outage(detail)], device-time order
        v
    recorder.py  Recorder (thread ``pipeline``, ring reader ``recorder``): stillness verdicts,
        |        faults, ticks -> DatasetProtocol; rows in the recording window -> SampleWriter
        |        (samplefile); seal at a final state
        |-- outcomes: transition, seal, Deferred(final state) --> persist.py  Persistence
        |            (storage writes retried; final states stored once the database is back)
        |-- events: Publisher.transition/dataset/device -------> live.py  HubPublisher
        '-- Recorder.snapshot() -> DatasetSnapshot ---> live.py  Live (thread ``live``, ring
                                                        |     reader ``live``): samples,
                                                        |     stillness, counters -> hub
                                                        '-> views.py  Views: the API's reads

    facade.py    Bench: builds the stages, starts/stops their threads, arm and action (under
                 the recorder's lock), and delegates every query to Views.

Hand-offs, each one way:

* acquire -> recorder: :class:`~benchd.bench.handoff.Rows` (samples the recorder's ring
  cursor got, the number it lost in the ring just before them, and every link fault stamped
  up to their last device time) and :class:`~benchd.bench.handoff.Outage` (the link was lost
  after the rows handed so far), through a :class:`~benchd.bench.handoff.Feed`.
* recorder -> persistence: a transition, a seal, or a
  :class:`~benchd.bench.handoff.Deferred` final state that could not be stored.
* recorder -> publisher: transitions and :class:`~benchd.bench.handoff.DatasetSnapshot`s;
  acquisition and persistence -> publisher: the device's state (``Publisher.device``).
* recorder -> live, views: :meth:`Recorder.snapshot` (a frozen ``DatasetSnapshot``);
  persistence -> views: :meth:`Persistence.pending`; acquisition -> everyone: ``LinkState``.

Imports run one way too: ``handoff`` and ``errors`` are leaves; ``acquire``, ``persist`` and
``live`` import only them; ``recorder`` adds ``persist``; ``views`` reads ``acquire``,
``recorder`` and ``persist``; ``facade`` imports them all.  A sample walks driver -> acquire
-> ring -> recorder -> sample file and never comes back to the façade.
"""

from __future__ import annotations

from benchd.bench.errors import BenchBusy, BenchLocked, RecordingError, StorageUnavailable
from benchd.bench.facade import Bench

__all__ = ["Bench", "BenchBusy", "BenchLocked", "RecordingError", "StorageUnavailable"]
