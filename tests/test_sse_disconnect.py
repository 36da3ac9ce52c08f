"""A live-stream client that disconnects while events flow is not a server error.

FastAPI's SSE keep-alive task raises ``ExceptionGroup[BrokenResourceError]`` when the client
goes away while it is inside a send (fastapi discussion #15725), which uvicorn logs as
"Exception in ASGI application" on every page reload under a busy stream (seen in the soak).
``benchd.api.events.QuietDisconnect`` swallows exactly that group once the response started.
"""

from __future__ import annotations

from collections.abc import AsyncIterator

import anyio
import pytest
from fastapi import FastAPI
from fastapi.sse import EventSourceResponse, ServerSentEvent

from benchd.api.events import QuietDisconnect


def _app(fail_after: int | None = None) -> FastAPI:
    app = FastAPI()

    @app.get("/api/events", response_class=EventSourceResponse)
    async def events() -> AsyncIterator[ServerSentEvent]:
        i = 0
        while True:  # a busy stream: the keep-alive task is almost always inside a send
            i += 1
            if fail_after is not None and i > fail_after:
                raise ValueError("a real error in the stream")
            yield ServerSentEvent(data={"i": i})
            await anyio.sleep(0)

    return app


def _drive(app: object, disconnect_after_s: float = 0.1) -> int:
    """One request that disconnects after a while, with a slow client; returns messages sent."""
    sent = 0
    calls = 0

    async def receive() -> dict:
        nonlocal calls
        calls += 1
        if calls == 1:
            return {"type": "http.request", "body": b"", "more_body": False}
        await anyio.sleep(disconnect_after_s)
        return {"type": "http.disconnect"}

    async def send(msg: dict) -> None:
        nonlocal sent
        sent += 1
        await anyio.sleep(0.001)  # socket back-pressure

    scope = {"type": "http", "method": "GET", "path": "/api/events", "headers": [],
             "query_string": b"", "http_version": "1.1", "scheme": "http",
             "server": ("test", 80), "client": ("client", 1), "root_path": "", "app": app}
    anyio.run(app, scope, receive, send)
    return sent


def test_fastapi_still_raises_on_a_busy_disconnect_without_the_guard() -> None:
    # The upstream behaviour the guard exists for (if FastAPI fixes it, this test says so
    # and the guard can go).
    errors = 0
    for _ in range(5):
        try:
            _drive(_app())
        except BaseExceptionGroup:
            errors += 1
    assert errors > 0


def test_disconnect_is_quiet_with_the_guard() -> None:
    for _ in range(10):
        assert _drive(QuietDisconnect(_app())) > 1  # streamed, then ended without an error


def test_other_stream_errors_still_propagate() -> None:
    with pytest.raises(BaseException) as info:
        _drive(QuietDisconnect(_app(fail_after=3)), disconnect_after_s=5.0)
    err = info.value
    found = err.subgroup(ValueError) if isinstance(err, BaseExceptionGroup) else err
    assert found is not None and "a real error in the stream" in repr(found)


def test_the_daemon_app_has_the_guard(client: object) -> None:
    assert any(m.cls is QuietDisconnect for m in client.app.user_middleware)

