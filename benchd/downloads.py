"""Heavy downloads (a dataset's CSV, a campaign zip) in bounded memory, a few at a time.

Each download takes a slot of :class:`DownloadSlots` (``max_downloads`` in the settings) for
as long as its body streams; without a free slot the request gets 503 with ``Retry-After``
at once, so parallel GETs of large datasets can neither exhaust memory nor the thread pool.
The body is produced chunk by chunk (sample files are read ~3 MiB at a time; a campaign zip
is written to a temporary file first, then streamed from it and removed).
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from fastapi import HTTPException, status
from fastapi.responses import StreamingResponse

CHUNK = 1 << 20


class DownloadSlots:
    def __init__(self, n: int) -> None:
        self.n = n
        self._sem = threading.BoundedSemaphore(n)
        self._lock = threading.Lock()
        self.active = 0

    def take(self) -> None:
        """A slot, or 503 naming the limit (nothing started)."""
        if not self._sem.acquire(blocking=False):
            raise HTTPException(
                status.HTTP_503_SERVICE_UNAVAILABLE,
                detail=f"{self.n} downloads are already in progress (max_downloads); "
                "try again when one has finished",
                headers={"Retry-After": "5"})
        with self._lock:
            self.active += 1

    def give(self) -> None:
        with self._lock:
            self.active -= 1
        self._sem.release()


def _released(slots: DownloadSlots, body: Iterator[bytes]) -> Iterator[bytes]:
    """``body``, giving the slot back when it ends, fails, or the client goes away."""
    try:
        yield from body
    finally:
        close = getattr(body, "close", None)
        if close is not None:
            close()
        slots.give()


def stream(slots: DownloadSlots, body: Iterator[bytes], media_type: str, filename: str,
           size: int | None = None) -> StreamingResponse:
    """A streaming response holding a slot taken by the caller."""
    headers = {"Content-Disposition": f'attachment; filename="{filename}"'}
    if size is not None:
        headers["Content-Length"] = str(size)
    return StreamingResponse(_released(slots, body), media_type=media_type, headers=headers)


def spooled(write: Callable[[IO[bytes]], Any], directory: str | os.PathLike[str] | None
            ) -> tuple[Iterator[bytes], int]:
    """Run ``write(file)`` into a temporary file (in ``directory``), then return an
    iterator over its bytes (the file is removed once read or abandoned) and its size."""
    fd, name = tempfile.mkstemp(prefix="benchd-download-", suffix=".tmp", dir=directory)
    path = Path(name)
    try:
        fh = os.fdopen(fd, "w+b")
        try:
            write(fh)
            size = fh.tell()
            fh.seek(0)
        except BaseException:
            fh.close()
            raise
    finally:
        path.unlink(missing_ok=True)  # the open file stays readable; nothing is left behind

    def body() -> Iterator[bytes]:
        with fh:
            while chunk := fh.read(CHUNK):
                yield chunk

    return body(), size
