"""Guards around the API: request body limits, the Host check, the seal check at start-up.

- :class:`BodyLimit` (pure ASGI middleware): a request body above its limit gets 413 naming
  the limit, before the route reads it; ``Content-Length`` is checked up front and a body
  without one (chunked) is counted as it streams.  JSON bodies are small (``max_body_bytes``,
  1 MiB by default); the campaign zip import has its own limit (``max_import_bytes``).
- :func:`trusted_hosts`: Starlette's ``TrustedHostMiddleware`` with ``allowed_hosts``
  (localhost names by default), so a DNS-rebinding page (its own name pointing at
  127.0.0.1) gets 400 instead of the bench's data.
- :class:`SealCheck`: every sealed sample file recomputed against its stored sha256 in a
  background thread at start-up; ``/api/health`` shows its progress and any file that no
  longer matches.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

from starlette.middleware.trustedhost import TrustedHostMiddleware

from benchd.errors import BenchdError
from benchd.storage import Storage
from benchd.stores.rows import SealedFileCheck


class BodyTooLarge(BenchdError):
    pass


class TrackedSend:
    """An ASGI ``send`` that remembers whether the response has started (after that, an
    error can no longer be answered with a status of its own)."""

    def __init__(self, send: Any) -> None:
        self.send = send
        self.started = False

    async def __call__(self, msg: dict) -> None:
        if msg["type"] == "http.response.start":
            self.started = True
        await self.send(msg)


class BodyLimit:
    def __init__(self, app: Any, default: int, per_path: dict[str, int] | None = None) -> None:
        self.app = app
        self.default = int(default)
        self.per_path = dict(per_path or {})

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.per_path.get(scope.get("path", ""), self.default)
        length = None
        for k, v in scope.get("headers", ()):
            if k == b"content-length":
                try:
                    length = int(v)
                except ValueError:
                    length = None
        if length is not None and length > limit:
            await self._reject(send, limit)
            return
        seen = 0
        tracked = TrackedSend(send)

        async def counted() -> dict:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    raise BodyTooLarge
            return msg

        try:
            await self.app(scope, counted, tracked)
        except BodyTooLarge:
            if not tracked.started:
                await self._reject(send, limit)

    @staticmethod
    async def _reject(send: Any, limit: int) -> None:
        body = json.dumps({"detail": f"request body larger than {limit} bytes (the limit "
                                     "for this route)"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


def trusted_hosts(app: Any, hosts: list[str]) -> None:
    """Accept only requests whose Host header names one of ``hosts`` ('*' = any)."""
    if "*" not in hosts:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(hosts))


class SealCheck:
    """Verify every sealed file in a background thread; :meth:`status` for health."""

    def __init__(self, storage: Storage) -> None:
        self.storage = storage
        self.state = "pending"
        self.checked = 0
        self.bad: list[SealedFileCheck] = []
        self.error = ""
        self.started_at: float | None = None
        self.finished_at: float | None = None
        self._thread = threading.Thread(target=self._run, name="benchd-seals", daemon=True)

    def start(self) -> None:
        self.started_at = time.time()
        self.state = "running"
        self._thread.start()

    def _run(self) -> None:
        try:
            for r in self.storage.verify_sealed():
                self.checked += 1
                if not r.ok:
                    self.bad.append(r)
            self.state = "done"
        except Exception as err:  # a database error must not kill silently: health says
            self.state = "failed"
            self.error = f"{type(err).__name__}: {err}"
        self.finished_at = time.time()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def status(self) -> dict[str, Any]:
        return {"state": self.state, "checked": self.checked,
                "bad": [b.model_dump() for b in self.bad[:20]], "n_bad": len(self.bad),
                "error": self.error or None,
                "finished_at": self.finished_at}


def crashpoint(name: str) -> None:
    """``BENCHD_CRASH_AT=<name>`` kills the daemon with SIGKILL right here: how the kill -9
    tests reach the narrow windows between two writes (``seal``: the sample file fsync'd,
    the database not yet committed; ``solve_result``: a solve's result computed, not yet
    stored; ``import_commit``: an import's sample files written, its rows not yet
    committed).  Unset in production: one dictionary lookup."""
    import os

    if os.environ.get("BENCHD_CRASH_AT") == name:
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def holdpoint(name: str) -> None:
    """``BENCHD_HOLD_AT=<name>`` blocks the calling thread here for good: how the lab
    acceptance test holds a solve mid-way (``solve_progress``: in the solve's process,
    right after it reported a progress above 0) while its ``benchd worker`` keeps the lease
    and stores that progress, until the test SIGKILLs the worker: no race against the solve
    finishing first.  Unset in production: one dictionary lookup."""
    import os

    if os.environ.get("BENCHD_HOLD_AT") == name:
        import threading

        threading.Event().wait()
