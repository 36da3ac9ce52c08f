"""The bench card follows a campaign's plan, in real headless Chromium against `benchd serve`
on the simulated bench (accelerated clock): "dataset n of N", the step in words, the next
plate preselected, a rejected step kept open, and a whole 5-dataset plan followed by the
page's own guidance (the simulated IMU runs the plan's own steps) ending with 5 complete
datasets and none rejected."""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from collections.abc import Iterator

import pytest
from playwright import sync_api
from test_web_browser import Daemon, Page, browser  # noqa: F401 - the shared fixtures

from solver.io.plan import plan_to_dict
from solver.plans import (
    PLATES,
    CompoundStep,
    FlipStep,
    HoldStep,
    Plan,
    PlanDataset,
    RotateStep,
    TurnsStep,
)

PLAN = Plan("five", "five short datasets with planned holds", dict(PLATES), (
    PlanDataset("level/turn-z", "level", (TurnsStep("z", 1, 6.0), HoldStep(6.0),
                                          TurnsStep("-z", 1, 6.0)), 8.0, 6.0),
    PlanDataset("side/flip-x", "side", (FlipStep("x", 4.0, 8.0),), 8.0, 6.0),
    PlanDataset("nose/rotate-y", "nose", (RotateStep("y", 90.0, 4.0), HoldStep(6.0),
                                          RotateStep("y", -90.0, 4.0)), 8.0, 6.0),
    PlanDataset("level/compound", "level", (CompoundStep(("x", "y"), 3.0, 6.0),), 8.0, 6.0),
    PlanDataset("side/turns-x", "side", (TurnsStep("x", 2, 8.0), TurnsStep("-x", 2, 8.0)),
                8.0, 6.0),
))

# The rejected step's campaign: its first dataset is one unbroken 50 s motion, so a re-lock
# pressed right after "unlock" is rejected whenever it lands (no motion seen yet, or still
# moving). PLAN's first dataset pauses 6 s after a 6 s turn: a click that took 0.75 s of
# wall time on a loaded host (8x clock) landed in that pause, was a valid re-lock, and the
# dataset completed instead.
REJECT_PLAN = Plan("five-reject", "PLAN, its first dataset one long motion", dict(PLATES), (
    PlanDataset("level/turns-z", "level", (TurnsStep("z", 5, 50.0),), 8.0, 6.0),
    *PLAN.datasets[1:],
))


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    d = Daemon(tmp_path_factory.mktemp("benchd-plan-web"), "--sim-speed", "8",
               "--sim-rate", "100")
    yield d
    d.stop()


def _post(daemon: Daemon, path: str, body: dict) -> dict:
    req = urllib.request.Request(daemon.base + path, data=json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json",
                                          "Authorization": f"Bearer {daemon.token}"})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return json.loads(r.read())
    except urllib.error.HTTPError as err:
        raise AssertionError(f"POST {path}: {err.code} {err.read().decode()}") from None


def _campaign(daemon: Daemon, name: str, plan: Plan = PLAN) -> int:
    """A campaign for the simulated device (its own template) that carries ``plan``."""
    from solver.model import Calibration

    deadline = time.monotonic() + 30
    while "imu" not in (tpl := daemon.get("/api/bench/config")["campaign_template"]):
        assert time.monotonic() < deadline, "the simulated device never described itself"
        time.sleep(0.2)
    c = _post(daemon, "/api/campaigns", {**tpl, "name": name, "plan": plan_to_dict(plan),
                                          "initial_calibration": Calibration.nominal().to_dict()})
    return int(c["id"])


def _open(pg: Page, daemon: Daemon, cid: int) -> None:
    """Load the page on the campaign's route (the token is kept for the session)."""
    p = pg.page
    p.goto(f"{daemon.base}/#/campaign/{cid}")
    p.wait_for_function("window.__probe?.ready === true")
    p.wait_for_selector("#plan:not([hidden])", timeout=15000)


def _state(pg: Page) -> str:
    return pg.page.get_attribute("#state", "data-state") or ""


def _wait_still(pg: Page) -> None:
    """The simulated IMU has finished any motion: the page shows it still, twice 1 s apart."""
    for _ in range(2):
        pg.page.wait_for_selector("#still[data-still='true']", timeout=60000)
        pg.page.wait_for_timeout(1000)


def _click(pg: Page, sel: str) -> None:
    """Press a button the page suggests once, then wait for the state it leads to (the page
    may move on meanwhile: then no click)."""
    before = _state(pg)
    try:
        pg.page.click(sel, timeout=1000)
    except sync_api.TimeoutError:
        return
    pg.page.wait_for_function("s => document.querySelector('#state').dataset.state !== s",
                              arg=before, timeout=30000)


def _follow(pg: Page, daemon: Daemon, steps: int, seen: list[str]) -> list[str]:
    """Do what the page says until ``steps`` more datasets are complete; returns the final
    states of the datasets recorded."""
    p = pg.page
    finals: list[str] = []
    last_id = None
    deadline = time.monotonic() + 240
    while len([f for f in finals if f == "complete"]) < steps:
        assert time.monotonic() < deadline, f"stuck at {_state(pg)}; log:\n{daemon.log()}"
        words = p.inner_text("#next-action")
        if not seen or seen[-1] != words:
            seen.append(words)
        state = _state(pg)
        ds_id = p.inner_text("#ds-id")
        if state in ("complete", "rejected", "aborted") and ds_id != last_id:
            finals.append(state if state == "complete" else f"{state}: "
                          f"{p.inner_text('#ds-reason')}")
            last_id = ds_id
        if state in ("none", "complete", "rejected", "aborted") and p.is_enabled("#arm-btn"):
            if len([f for f in finals if f == "complete"]) >= steps:
                break
            _wait_still(pg)
            p.click("#arm-btn")
            p.wait_for_function("() => document.querySelector('#state').dataset.state "
                                "=== 'armed'", timeout=30000)
        elif words.startswith(("Lock the IMU", "Re-lock on plate")):
            _click(pg, "#act-locked")
        elif words.startswith("Unlock and move"):
            _click(pg, "#act-unlocked")
        p.wait_for_timeout(100)
    return finals


def test_bench_card_follows_a_five_dataset_plan(browser: object, daemon: Daemon) -> None:  # noqa: F811
    pg = Page(browser, daemon, viewport={"width": 1366, "height": 900})
    try:
        p = pg.page
        # A rejected step stays open: unlock and re-lock at once (no motion seen yet, or
        # still moving: the protocol rejects it either way).
        cid = _campaign(daemon, "plan-reject", REJECT_PLAN)
        _open(pg, daemon, cid)
        assert p.inner_text("#plan-progress") == "dataset 1 of 5"
        assert "plate level · 5 turns about z in 50 s" in p.inner_text("#plan-step")
        assert p.input_value("#arm-plate") == "level"  # preselected
        p.click("#arm-btn")
        p.wait_for_selector("#state[data-state='armed']", timeout=30000)
        p.click("#act-locked")
        p.wait_for_selector("#state[data-state='ready']", timeout=30000)
        p.click("#act-unlocked")
        p.wait_for_selector("#state[data-state='motion']", timeout=30000)
        p.click("#act-locked")
        p.wait_for_selector("#state[data-state='rejected']", timeout=30000)
        assert p.inner_text("#ds-reason") in (
            "Reason: no motion seen after 'unlocked' before 'locked'",
            "Reason: 'locked' declared while still moving")
        p.wait_for_function("() => document.querySelector('#plan-list li')?.textContent"
                            ".includes('record again')", timeout=30000)
        assert p.inner_text("#plan-progress") == "dataset 1 of 5"
        assert p.get_attribute("#plan-list li", "data-status") == "open"
        _wait_still(pg)

        # A whole plan, following the page's own guidance.
        cid = _campaign(daemon, "plan-follow")
        _open(pg, daemon, cid)
        seen: list[str] = []
        plates_armed = []
        p.expose_function("noteArm", lambda v: plates_armed.append(v))
        p.evaluate("document.querySelector('#arm-btn').addEventListener('click', "
                   "() => noteArm(document.querySelector('#arm-plate').value))")
        finals = _follow(pg, daemon, 5, seen)
        assert finals == ["complete"] * 5, (finals, seen)
        assert plates_armed == [d.plate for d in PLAN.datasets]  # preselected, in order
        assert any(w.startswith("hold — motion continues") for w in seen), seen
        assert any("planned rest" in w for w in seen), seen
        assert p.evaluate("__probe.planAlerts") >= 5  # one rest alert per dataset
        p.wait_for_function("() => document.querySelector('#plan-done').textContent"
                            " === '(5 of 5 done)'", timeout=30000)
        assert p.inner_text("#plan-progress") == "all 5 datasets done"
        states = [d["state"] for d in daemon.get(f"/api/campaigns/{cid}")["datasets"]]
        assert states == ["complete"] * 5
        plan = daemon.get(f"/api/campaigns/{cid}/plan")
        assert [it["status"] for it in plan["items"]] == ["done"] * 5
        pg.shot("bench-plan-done")
        assert pg.errors == []
    finally:
        pg.close()
