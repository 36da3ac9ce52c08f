"""GET /api/events: the live stream (server-sent events, FastAPI's native ``fastapi.sse``).

Each SSE message has ``event: <class>`` and ``data: <one JSON object with a "class" field>``
(see :mod:`benchd.events`).  Each client has its own bounded queue in the hub: a slow client
loses events (and is told with a ``dropped`` message), never slows anybody else.
"""

from __future__ import annotations

from collections.abc import AsyncIterator

from fastapi import APIRouter, Request
from fastapi.sse import EventSourceResponse, ServerSentEvent

from benchd.deps import BenchDep, HubDep

router = APIRouter(tags=["events"])


@router.get("/api/events", response_class=EventSourceResponse)
async def events(request: Request, hub: HubDep, bench: BenchDep) -> AsyncIterator[ServerSentEvent]:
    sub = hub.subscribe()
    try:
        hello = hub.make_event("hello", {"bench": bench.snapshot(), "clients": hub.clients})
        yield ServerSentEvent(raw_data=hello.data, event=hello.cls, id=str(hello.seq))
        while not request.app.state.stopping:
            for ev in await sub.get(timeout=1.0):
                yield ServerSentEvent(raw_data=ev.data, event=ev.cls, id=str(ev.seq))
    finally:
        hub.unsubscribe(sub)
