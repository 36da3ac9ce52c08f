"""The technician's page in Debian's Chromium through Playwright (never a downloaded browser):
the paths the page tests need, and :class:`Page`, a fresh browser context with the page
loaded.  The ``browser`` fixture (one Chromium per test module) is in tests/conftest.py.

Importing this module skips the importing test module (or test) when a need is missing:
`pip install playwright` (Python package only), `apt-get install chromium`, `npm ci` in web/
(uPlot).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from helpers.serve import Daemon

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"
PROBE = ROOT / "tests" / "page_probe.js"  # the tests' init script: what they read of the page
CHROMIUM = Path("/usr/bin/chromium")
UPLOT = ROOT / "web" / "node_modules" / "uplot" / "dist" / "uPlot.iife.min.js"
CHROME_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
if not CHROMIUM.exists():
    pytest.skip("Debian chromium missing: apt-get install -y chromium", allow_module_level=True)
if not UPLOT.exists():
    pytest.skip("uPlot missing: run `npm ci` in web/", allow_module_level=True)
if not (ROOT / "benchd" / "serve.py").exists():
    pytest.skip("benchd serve not available yet (benchd/serve.py)", allow_module_level=True)


class Page:
    """A fresh browser context with the page loaded; collects console errors."""

    def __init__(self, browser: object, daemon: Daemon, **ctx: object) -> None:
        self.ctx = browser.new_context(**ctx)
        # What the tests read of the page (window.__probe), from the test's side.
        self.ctx.add_init_script(path=str(PROBE))
        self.page = self.ctx.new_page()
        self.errors: list[str] = []
        self.page.on(
            "console", lambda m: self.errors.append(m.text) if m.type == "error" else None
        )
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))
        self.page.goto(daemon.url)
        self.page.wait_for_function("window.__probe?.ready === true")

    def shot(self, name: str, full_page: bool = True) -> Path:
        ARTIFACTS.mkdir(exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=full_page)
        return path

    def close(self) -> None:
        self.ctx.close()
