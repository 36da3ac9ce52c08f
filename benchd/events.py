"""Live event hub: many SSE clients, each with its own bounded queue.

Publishers are any thread (acquisition, recorder, solve monitor, API handlers); consumers are
asyncio tasks (one per SSE client).  ``publish`` never blocks and never waits on a client: an
event is serialized once, offered to every client's queue, and a full queue drops the event
*for that client only*; the client then receives a ``{"class": "dropped", "count": n}`` notice
before its next event (gpsd style: every message is one JSON object with a ``class`` field).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

# Event classes sent to clients (documented in docs/api.md).
EVENT_CLASSES = (
    "hello",
    "sample",
    "transition",
    "stillness",
    "counters",
    "dataset",
    "solve",
    "device",
    "import",  # campaign zip import progress (stage, done, total)
    "dropped",
)


@dataclass(frozen=True, slots=True)
class Event:
    seq: int
    cls: str
    data: str  # JSON text, serialized once for all clients


def _clean(obj: Any) -> Any:
    """JSON has no NaN/inf: send null instead of a non-standard token."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


class Subscription:
    """One client's bounded queue.  ``offer`` runs in any thread, ``get`` in the client's loop."""

    def __init__(self, hub: EventHub, maxlen: int, loop: asyncio.AbstractEventLoop) -> None:
        self._hub = hub
        self._maxlen = maxlen
        self._loop = loop
        self._q: deque[Event] = deque()
        self._lock = threading.Lock()
        self._wake = asyncio.Event()
        self._signalled = False
        self.dropped_pending = 0
        self.dropped_total = 0
        self.delivered = 0
        self.closed = False

    def offer(self, ev: Event) -> bool:
        """Queue ``ev`` or drop it if full; wake the consumer.  Returns False if dropped."""
        with self._lock:
            if len(self._q) >= self._maxlen:
                self.dropped_pending += 1
                self.dropped_total += 1
                return False
            self._q.append(ev)
            signal = not self._signalled
            self._signalled = True
        if signal:
            try:
                self._loop.call_soon_threadsafe(self._wake.set)
            except RuntimeError:  # the client's loop is gone: forget the client
                self.closed = True
                self._hub.unsubscribe(self)
        return True

    async def get(self, timeout: float | None = None) -> list[Event]:
        """All queued events (a ``dropped`` notice first if any were dropped); [] on timeout."""
        if not self._q and not self.dropped_pending:
            try:
                await asyncio.wait_for(self._wake.wait(), timeout)
            except TimeoutError:
                return []
        with self._lock:
            self._wake.clear()
            self._signalled = False
            out = list(self._q)
            self._q.clear()
            dropped, self.dropped_pending = self.dropped_pending, 0
        if dropped:
            out.insert(0, self._hub.make_event("dropped", {"count": dropped}))
        self.delivered += len(out)
        return out

    @property
    def queued(self) -> int:
        return len(self._q)


class EventHub:
    """Fan-out of events to subscribers; thread-safe, never blocks the publisher."""

    def __init__(self, queue_size: int = 256) -> None:
        self.queue_size = queue_size
        self._subs: set[Subscription] = set()
        self._lock = threading.Lock()
        self._seq = itertools.count(1)
        self.published = 0
        self.dropped = 0
        self.last: dict[str, Event] = {}  # latest event of each class, for new clients

    def make_event(self, cls: str, payload: dict[str, Any]) -> Event:
        if cls not in EVENT_CLASSES:
            raise ValueError(f"unknown event class {cls!r}; allowed {EVENT_CLASSES}")
        seq = next(self._seq)
        body = {"class": cls, "seq": seq, "t_pub": time.time(), **payload}
        return Event(seq, cls, json.dumps(_clean(body), separators=(",", ":")))

    def publish(self, cls: str, payload: dict[str, Any] | None = None) -> Event:
        ev = self.make_event(cls, payload or {})
        with self._lock:
            subs = tuple(self._subs)
            self.published += 1
            if cls in ("device", "counters", "stillness"):
                self.last[cls] = ev
        for s in subs:
            if not s.offer(ev):
                self.dropped += 1
        return ev

    def subscribe(self, maxlen: int | None = None) -> Subscription:
        """Call from the consumer's event loop."""
        sub = Subscription(self, maxlen or self.queue_size, asyncio.get_running_loop())
        with self._lock:
            self._subs.add(sub)
            last = list(self.last.values())
        for ev in last:  # a new page sees the device state at once
            sub.offer(ev)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            self._subs.discard(sub)

    @property
    def clients(self) -> int:
        return len(self._subs)
