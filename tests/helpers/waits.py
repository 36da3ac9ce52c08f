"""Polling waits for the tests that watch a real daemon or device from outside."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def wait_for(fn: Callable[[], Any], timeout: float = 60.0, step: float = 0.02) -> Any:
    """``fn()``'s first truthy value, polled every ``step`` s; fails after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = fn()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"condition not met within {timeout} s")
