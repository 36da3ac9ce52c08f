"""GET /api/events: the live stream (server-sent events, FastAPI's native ``fastapi.sse``).

Each SSE message has ``event: <class>`` and ``data: <one JSON object with a "class" field>``
(see :mod:`benchd.events`).  Each client has its own bounded queue in the hub: a slow client
loses events (and is told with a ``dropped`` message), never slows anybody else.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Any

import anyio
from fastapi import Request
from fastapi.sse import EventSourceResponse, ServerSentEvent

from benchd.api.contract import Router
from benchd.deps import BenchDep, HubDep
from benchd.guards import TrackedSend

router = Router(tags=["events"])


@router.get("/api/events", response_class=EventSourceResponse, name="stream")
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


class QuietDisconnect:
    """Pure ASGI middleware: a live-stream client that goes away is not a server error.

    FastAPI's SSE keep-alive task can be inside its send when the client disconnects; the
    request's exit stack closes the stream first and the task group raises
    ``ExceptionGroup[BrokenResourceError]``, which uvicorn logs as "Exception in ASGI
    application" on ordinary page reloads (fastapi discussion #15725, not fixed upstream).
    Once the response has started, a group made only of those two anyio errors means the
    peer is gone: swallowed.  Any other error still propagates.
    """

    GONE = (anyio.BrokenResourceError, anyio.ClosedResourceError)

    def __init__(self, app: Any, path: str = "/api/events") -> None:
        self.app = app
        self.path = path

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope.get("path") != self.path:
            await self.app(scope, receive, send)
            return
        tracked = TrackedSend(send)
        try:
            await self.app(scope, receive, tracked)
        except BaseExceptionGroup as eg:
            _, rest = eg.split(self.GONE)
            if not tracked.started or rest is not None:
                raise
