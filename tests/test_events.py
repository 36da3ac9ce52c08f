"""Event hub: fan-out, per-client bounded queues, drop notices, publishing from threads."""

from __future__ import annotations

import asyncio
import json
import threading
import time

import pytest

from benchd.events import EventHub


def _payloads(events):
    return [json.loads(e.data) for e in events]


def test_every_client_gets_every_event_in_order():
    async def main():
        hub = EventHub(queue_size=100)
        subs = [hub.subscribe() for _ in range(3)]
        for i in range(20):
            hub.publish("sample", {"i": i})
        out = []
        for s in subs:
            evs = await s.get(timeout=1.0)
            out.append([p["i"] for p in _payloads(evs)])
        return out

    got = asyncio.run(main())
    assert got == [list(range(20))] * 3


def test_stalled_client_drops_and_is_told_while_others_get_everything():
    async def main():
        hub = EventHub(queue_size=8)
        slow, fast = hub.subscribe(), hub.subscribe()
        fast_seen = []
        for i in range(50):
            hub.publish("sample", {"i": i})
            fast_seen += [p["i"] for p in _payloads(await fast.get(timeout=1.0))]
        slow_events = _payloads(await slow.get(timeout=1.0))
        return hub, fast_seen, slow_events

    hub, fast_seen, slow_events = asyncio.run(main())
    assert fast_seen == list(range(50))
    assert slow_events[0]["class"] == "dropped" and slow_events[0]["count"] == 42
    assert [p["i"] for p in slow_events[1:]] == list(range(8))
    assert hub.dropped == 42


def test_publish_from_threads_never_blocks_on_a_stalled_client():
    async def main():
        hub = EventHub(queue_size=4)
        hub.subscribe()  # never read
        t0 = time.perf_counter()

        def worker():
            for i in range(5000):
                hub.publish("sample", {"i": i})

        threads = [threading.Thread(target=worker) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return hub, time.perf_counter() - t0

    hub, dt = asyncio.run(main())
    assert hub.published == 20000
    assert hub.dropped == 20000 - 4
    assert dt < 5.0


def test_cross_thread_publish_wakes_the_consumer():
    async def main():
        hub = EventHub()
        sub = hub.subscribe()
        threading.Timer(0.05, lambda: hub.publish("transition", {"to_state": "ready"})).start()
        t0 = time.perf_counter()
        evs = await sub.get(timeout=2.0)
        return evs, time.perf_counter() - t0

    evs, dt = asyncio.run(main())
    assert [p["to_state"] for p in _payloads(evs)] == ["ready"]
    assert dt < 1.0


def test_new_client_sees_latest_device_state_and_unknown_class_is_refused():
    async def main():
        hub = EventHub()
        hub.publish("device", {"connected": True})
        hub.publish("sample", {"i": 1})
        sub = hub.subscribe()
        return _payloads(await sub.get(timeout=1.0))

    evs = asyncio.run(main())
    assert [e["class"] for e in evs] == ["device"]
    with pytest.raises(ValueError, match="unknown event class"):
        EventHub().publish("bogus", {})


def test_non_finite_numbers_become_null():
    ev = EventHub().make_event("sample", {"x": float("nan"), "y": [1.0, float("inf")]})
    p = json.loads(ev.data)
    assert p["x"] is None and p["y"] == [1.0, None]
