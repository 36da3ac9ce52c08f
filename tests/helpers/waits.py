"""Polling waits for the tests that watch a real daemon or device from outside."""

from __future__ import annotations

import time


def wait_for(fn, timeout=60.0, step=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = fn()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"condition not met within {timeout} s")
