"""The technician's page against issue 12's problems 1 and 2 (the campaign shown and the
dataset card agree whatever the order of the answers; a first campaign from the form records
without edits), in Debian's Chromium via Playwright against a real `benchd serve` on the
simulated IMU (tests/helpers/page_daemon.py).  One daemon and one browser serve the whole
module.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator

import pytest
from helpers.browser import Page
from helpers.page_daemon import (  # noqa: F401 (the api, daemon fixtures)
    RATE,
    Api,
    hold_next_poll,
    open_page,
    page_api,
    page_daemon,
    template_campaign,
)
from helpers.serve import Daemon


@pytest.fixture()
def page(browser: object, daemon: Daemon) -> Iterator[Page]:
    pg = open_page(browser, daemon)
    yield pg
    errors = list(pg.errors)
    pg.close()
    assert errors == [], f"console errors on the page: {errors}"


def _snap(p: object) -> dict:
    return p.evaluate("""() => ({
        sel: document.getElementById('campaign-select').value,
        sum: document.getElementById('campaign-summary').dataset.campaignId ?? null,
        shown: !document.getElementById('campaign-summary').hidden,
        bench: document.getElementById('bench-campaign').textContent,
        ds: document.getElementById('ds-id').textContent})""")


def test_1_fresh_loads_never_disagree_and_switch_clears_the_card(
        browser: object, daemon: Daemon, api: Api) -> None:
    a = template_campaign(api)
    plate = next(iter(api.get(f"/api/campaigns/{a}")["plates"]))
    did = api.post(f"/api/campaigns/{a}/datasets", {"plate": plate})["id"]
    b = template_campaign(api)  # the newest: an old page's default, racing the active one
    # 30 fresh loads: new tabs, nothing remembered (localStorage cleared before any script).
    ctx = browser.new_context(viewport={"width": 1366, "height": 900})
    ctx.add_init_script("localStorage.clear()")
    errors: list[str] = []
    took: list[float] = []
    try:
        for k in range(30):
            p = ctx.new_page()
            p.on("pageerror", lambda e: errors.append(str(e)))
            t0 = time.monotonic()
            p.goto(daemon.url, wait_until="commit")
            # Watch every frame from the start: the dropdown never disagrees with the summary.
            p.evaluate("""() => { window.__bad = []; const tick = () => {
                const s = document.getElementById('campaign-summary');
                const v = document.getElementById('campaign-select');
                if (s && v && !s.hidden && s.dataset.campaignId !== v.value)
                  window.__bad.push([v.value, s.dataset.campaignId]);
                requestAnimationFrame(tick); }; tick(); }""")
            p.wait_for_function(
                "id => document.getElementById('campaign-summary')?.dataset.campaignId === id"
                " && document.getElementById('ds-id').textContent !== '—'",
                arg=str(a), timeout=20000)
            s = _snap(p)
            assert p.evaluate("window.__bad") == [], f"load {k}"
            # The active dataset's campaign wins; the card names it and the dataset.
            assert s["sel"] == str(a) and s["bench"] == f"Campaign {a}", s
            assert s["ds"] == f"ds{did:04d}", s
            p.close()
            took.append(time.monotonic() - t0)
        print(f"\n30 fresh loads: median {sorted(took)[15]:.2f} s to the settled campaign")
        assert errors == []
    finally:
        ctx.close()
    try:
        # Switching to B while A's dataset is active: the card keeps naming A, Arm stays off.
        pg = open_page(browser, daemon)
        try:
            p = pg.page
            p.wait_for_function(f"document.getElementById('campaign-select').value === '{a}'")
            p.select_option("#campaign-select", str(b))
            p.wait_for_function(
                f"document.getElementById('campaign-summary').dataset.campaignId === '{b}'")
            assert _snap(p)["bench"] == f"Campaign {a}"
            assert p.is_visible("#bench-campaign-other") and p.is_disabled("#arm-btn")
            api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
            # Once it ended, a campaign switch leaves no dataset of another campaign on the card.
            p.select_option("#campaign-select", str(a))
            p.wait_for_selector("#state[data-state='aborted']", timeout=20000)
            p.select_option("#campaign-select", str(b))
            p.wait_for_function("document.getElementById('ds-id').textContent === '—'",
                                timeout=20000)
            assert _snap(p)["bench"] == f"Campaign {b}"
            p.wait_for_selector("#arm-btn:enabled", timeout=20000)
            assert pg.errors == []
        finally:
            pg.close()
    finally:
        if api.get(f"/api/datasets/{did}")["state"] == "armed":
            api.post(f"/api/datasets/{did}/actions", {"action": "abort"})


def _viewing_b_while_a_records(browser: object, daemon: Daemon, api: Api) -> tuple:
    """Campaign A with an armed dataset, a page showing campaign B (the card names A)."""
    a = template_campaign(api)
    plate = next(iter(api.get(f"/api/campaigns/{a}")["plates"]))
    did = api.post(f"/api/campaigns/{a}/datasets", {"plate": plate})["id"]
    b = template_campaign(api)
    pg = open_page(browser, daemon)
    p = pg.page
    p.wait_for_function(f"document.getElementById('campaign-select').value === '{a}'",
                        timeout=20000)
    p.wait_for_function(f"document.getElementById('ds-id').textContent === 'ds{did:04d}'",
                        timeout=20000)
    p.select_option("#campaign-select", str(b))
    p.wait_for_function(
        f"document.getElementById('campaign-summary').dataset.campaignId === '{b}'",
        timeout=20000)
    return a, b, did, pg


def test_1_a_a_slow_campaign_choice_is_not_undone_by_a_reload(
        browser: object, daemon: Daemon, api: Api) -> None:
    """The dataset ends while the technician's switch back to its campaign is still being
    fetched: the page's reload after the end (300 ms later) must not supersede that choice
    with the campaign shown before (a fresh-clone run failed test_1 on this under load)."""
    a, b, did, pg = _viewing_b_while_a_records(browser, daemon, api)
    p = pg.page
    held: list[object] = []

    def hold_first(route: object) -> None:
        if not held:
            held.append((route, route.fetch()))  # answered now, delivered after the reload
        else:
            route.continue_()

    try:
        reloads = p.evaluate("__probe.campaignReloads")
        p.route(re.compile(rf".*/api/campaigns/{a}$"), hold_first)
        api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
        p.select_option("#campaign-select", str(a))
        deadline = time.monotonic() + 20
        while not held and time.monotonic() < deadline:
            p.wait_for_timeout(50)  # route handlers run on this thread
        assert held, "the page did not fetch the campaign chosen"
        # The page saw the end and started its reload (a request for the same address waits
        # in the browser behind the held one, so it is counted by the page, not the route).
        p.wait_for_function("n => __probe.campaignReloads > n", arg=reloads,
                            timeout=20000)
        held[0][0].fulfill(response=held[0][1])
        try:
            p.wait_for_function(
                f"document.getElementById('campaign-summary').dataset.campaignId === '{a}'"
                " && document.getElementById('state').dataset.state === 'aborted'",
                timeout=20000)
        except Exception:
            raise AssertionError((_snap(p), p.evaluate("__probe.last.dataset"),
                                  p.evaluate("__probe.campaignReloads"), reloads,
                                  p.text_content("#state"), pg.errors)) from None
        assert p.input_value("#campaign-select") == str(a)
        assert pg.errors == []
    finally:
        pg.close()


def test_1_b_a_dataset_that_ended_elsewhere_returns_with_its_campaign(
        browser: object, daemon: Daemon, api: Api) -> None:
    """Aborted by a script while another campaign is shown: it leaves the card at once (the
    card never names B with A's finished dataset), and it is back when A is chosen again."""
    a, b, did, pg = _viewing_b_while_a_records(browser, daemon, api)
    p = pg.page
    try:
        api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
        p.wait_for_function("document.getElementById('ds-id').textContent === '—'",
                            timeout=20000)
        assert _snap(p)["bench"] == f"Campaign {b}"
        p.wait_for_selector("#arm-btn:enabled", timeout=20000)
        p.select_option("#campaign-select", str(a))
        p.wait_for_selector("#state[data-state='aborted']", timeout=20000)
        assert p.text_content("#ds-id") == f"ds{did:04d}"
        assert _snap(p)["bench"] == f"Campaign {a}"
        assert pg.errors == []
    finally:
        pg.close()


def test_1_c_a_token_is_pasted_into_the_banner_and_a_refused_one_says_so(
        browser: object, daemon: Daemon, api: Api) -> None:
    """Opened without ?token=: the banner asks for one; a wrong one is refused in words (401)
    and creates nothing; the right one, pasted, lets the page create a campaign."""
    ctx = browser.new_context(viewport={"width": 1366, "height": 900})
    try:
        p = ctx.new_page()
        p.goto(daemon.base + "/")
        p.wait_for_selector("#banner-token:not([hidden])", timeout=20000)
        assert "No access token" in p.text_content("#banner-token-text")
        p.wait_for_function(
            "document.querySelector('input[name=\"imu.serial\"]').value !== ''", timeout=20000)
        before = len(api.get("/api/campaigns"))
        p.fill("#token-input", "not-the-token")
        p.click("#token-use")
        assert p.is_hidden("#banner-token")
        p.click("#new-campaign summary")
        p.click("#create-campaign")
        p.wait_for_selector("#banner-token:not([hidden])", timeout=20000)
        assert "refused this tab's token" in p.text_content("#banner-token-text")
        assert "401" in p.text_content("#banner-token-text")
        assert len(api.get("/api/campaigns")) == before
        p.fill("#token-input", daemon.token)
        p.click("#token-use")
        assert p.is_hidden("#banner-token")
        p.click("#create-campaign")
        p.wait_for_function(f"() => document.getElementById('campaign-select').options.length"
                            f" > {before + 1}", timeout=20000)
        assert len(api.get("/api/campaigns")) == before + 1
        assert p.is_hidden("#banner-token")
        assert p.evaluate("Object.keys(localStorage).some(k => k.includes('token'))") is False
    finally:
        ctx.close()


def test_1_d_an_older_answer_never_turns_the_card_back(
        browser: object, daemon: Daemon, api: Api) -> None:
    """A GET of the dataset sent while it was armed, answered after the events of 'locked'
    and the start rest: the card must stay at ready (under load a CI run read "Hold still"
    after the page had shown ready: the 1 s poll's older answer had turned it back)."""
    a = template_campaign(api)
    plate = next(iter(api.get(f"/api/campaigns/{a}")["plates"]))
    did = api.post(f"/api/campaigns/{a}/datasets", {"plate": plate})["id"]
    pg = open_page(browser, daemon)
    p = pg.page
    try:
        p.wait_for_function(f"document.getElementById('ds-id').textContent === 'ds{did:04d}'"
                            " && document.getElementById('state').dataset.state === 'armed'",
                            timeout=30000)
        p.evaluate("""() => { window.__states = [];
            new MutationObserver(() => window.__states.push(
                document.getElementById('state').dataset.state)).observe(
                document.getElementById('state'), {attributes: true}); }""")
        route, armed = hold_next_poll(p, did, "armed")  # delivered after ready
        api.post(f"/api/datasets/{did}/actions", {"action": "locked"})
        p.wait_for_selector("#state[data-state='ready']", timeout=30000)  # from the events
        path = f"/api/datasets/{did}"
        answered = p.evaluate("path => __probe.answers[path] ?? 0", path)
        route.fulfill(response=armed)
        p.wait_for_function("([path, n]) => (__probe.answers[path] ?? 0) > n",
                            arg=[path, answered], timeout=30000)
        p.evaluate("() => new Promise((r) => setTimeout(r, 300))")
        states = p.evaluate("window.__states")
        after = states[states.index("ready"):]
        assert not {"armed", "plate_start"} & set(after), states
        assert p.get_attribute("#state", "data-state") == "ready"
        assert "Unlock and move" in p.inner_text("#next-action")
        assert pg.errors == []
    finally:
        pg.close()
        if api.get(f"/api/datasets/{did}")["state"] not in ("aborted", "complete", "rejected"):
            api.post(f"/api/datasets/{did}/actions", {"action": "abort"})


def test_1_e_a_late_answer_does_not_bring_back_a_dataset_set_aside(
        browser: object, daemon: Daemon, api: Api) -> None:
    """Campaign B shown while A's dataset is armed; the poll's GET of it, sent while armed, is
    answered after the abort had set it aside: the card must stay empty and name B (a loaded
    run read "Campaign A" there: the older answer was compared with the empty card only)."""
    a, b, did, pg = _viewing_b_while_a_records(browser, daemon, api)
    p = pg.page
    try:
        route, armed = hold_next_poll(p, did, "armed")  # delivered after the abort
        api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
        p.wait_for_function("document.getElementById('ds-id').textContent === '—'",
                            timeout=20000)
        p.evaluate("""() => { window.__ids = [];
            new MutationObserver(() => window.__ids.push(
                document.getElementById('ds-id').textContent)).observe(
                document.getElementById('ds-id'), {childList: true, characterData: true,
                                                   subtree: true}); }""")
        path = f"/api/datasets/{did}"
        answered = p.evaluate("path => __probe.answers[path] ?? 0", path)
        route.fulfill(response=armed)
        p.wait_for_function("([path, n]) => (__probe.answers[path] ?? 0) > n",
                            arg=[path, answered], timeout=30000)
        p.evaluate("() => new Promise((r) => setTimeout(r, 300))")
        ids = p.evaluate("window.__ids")  # every text the card's dataset id took meanwhile
        assert set(ids) <= {"—"} and _snap(p)["ds"] == "—", ids
        assert _snap(p)["bench"] == f"Campaign {b}"
        # Set aside, not lost: choosing A again shows it, aborted.
        p.select_option("#campaign-select", str(a))
        p.wait_for_selector("#state[data-state='aborted']", timeout=20000)
        assert p.text_content("#ds-id") == f"ds{did:04d}"
        assert pg.errors == []
    finally:
        pg.close()


def test_2_4_7_campaign_from_the_form_records_without_edits(page: Page, api: Api) -> None:
    p = page.page
    p.wait_for_function(
        "document.querySelector('input[name=\"imu.serial\"]').value !== ''", timeout=15000)
    before = {c["id"] for c in api.get("/api/campaigns")}
    p.click("#new-campaign summary")
    assert p.input_value('input[name="sample_rate_hz"]') == str(float(RATE)).rstrip("0").rstrip(".")
    p.click("#create-campaign")  # no edit at all
    p.wait_for_function(
        "ids => { const v = document.getElementById('campaign-select').value;"
        " return v !== '' && !ids.includes(Number(v)); }", arg=sorted(before), timeout=20000)
    cid = int(p.input_value("#campaign-select"))
    assert api.get(f"/api/campaigns/{cid}")["sample_rate_hz"] == float(RATE)
    # The info banner floats: it does not push the bench down.
    assert p.evaluate("getComputedStyle(document.getElementById('banner-error')).position") \
        == "fixed"
    assert p.is_hidden("#arm-reason")
    p.focus("#arm-btn")
    p.keyboard.press("Enter")  # 7: by keyboard
    p.wait_for_selector("#state[data-state='armed']", timeout=20000)
    ds = api.get(f"/api/campaigns/{cid}")["datasets"][-1]
    name = f"ds{ds['id']:04d}"
    # 7: the focus moved to the next action, not to the page body.
    assert p.evaluate("document.activeElement.id") == "act-locked"
    # 4: one name on the card, in the table and in the download.
    assert p.text_content("#ds-id") == name
    p.wait_for_function(
        "n => [...document.querySelectorAll('#datasets-table tbody tr td:first-child')]"
        ".some(td => td.textContent === n)", arg=name, timeout=20000)
    link = p.locator("#datasets-table tbody tr", has_text=name).locator("a")
    assert link.get_attribute("download") == f"{name}.csv"
    # 7: Abort asks for a confirmation on the same button.
    p.click("#act-abort")
    assert p.inner_text("#act-abort") == "Confirm abort"
    p.wait_for_timeout(300)
    assert api.get(f"/api/datasets/{ds['id']}")["state"] == "armed"
    p.click("#act-abort")
    p.wait_for_selector("#state[data-state='aborted']", timeout=20000)
    # 2: a campaign for another rate shows the mismatch before Arm, and Arm is disabled.
    other = template_campaign(api, sample_rate_hz=100.0)
    p.focus("#campaign-select")  # the list refreshes when the technician goes to it
    p.select_option("#campaign-select", str(other))
    p.wait_for_selector("#arm-reason:not([hidden])", timeout=20000)
    assert "100 Hz" in p.inner_text("#arm-reason") and f"{RATE} Hz" in p.inner_text("#arm-reason")
    assert p.is_disabled("#arm-btn")


def test_2_a_late_campaign_list_does_not_undo_a_new_campaign(
        browser: object, daemon: Daemon, api: Api) -> None:
    """The page's first GET /api/campaigns is held until the technician has created a campaign:
    that list, older than the creation, must neither select an older campaign nor drop the new
    one from the dropdown (CI failed once on this race under load)."""
    template_campaign(api)  # an older campaign the stale list would fall back to
    ctx = browser.new_context(viewport={"width": 1366, "height": 900})
    held: list[object] = []
    first = [True]

    def hold_first_list(route: object) -> None:
        if route.request.method == "GET" and first[0]:
            first[0] = False
            held.append((route, route.fetch()))  # answered now, delivered later: a stale list
        else:
            route.continue_()

    try:
        p = ctx.new_page()
        errors: list[str] = []
        p.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        p.route(re.compile(r".*/api/campaigns$"), hold_first_list)
        p.goto(daemon.url)
        p.wait_for_function(
            "document.querySelector('input[name=\"imu.serial\"]').value !== ''", timeout=15000)
        deadline = time.monotonic() + 15
        while not held and time.monotonic() < deadline:
            p.wait_for_timeout(50)  # the route handler's fetch completes on this thread
        assert len(held) == 1, "the page's first campaign list was not requested"
        before = sorted(c["id"] for c in api.get("/api/campaigns"))
        p.click("#new-campaign summary")
        p.click("#create-campaign")
        p.wait_for_function(
            "ids => { const v = document.getElementById('campaign-select').value;"
            " return v !== '' && !ids.includes(Number(v)) &&"
            " document.getElementById('campaign-summary')?.dataset.campaignId === v; }",
            arg=before, timeout=20000)
        new_id = p.input_value("#campaign-select")
        with p.expect_request_finished(lambda r: r.url.endswith("/api/campaigns")):
            held[0][0].fulfill(response=held[0][1])
        # Let the page act on the stale answer (and fetch whatever it would select).
        p.evaluate("() => new Promise((r) => setTimeout(r, 500))")
        assert p.input_value("#campaign-select") == new_id
        assert p.evaluate("document.getElementById('campaign-summary').dataset.campaignId") \
            == new_id
        assert new_id in p.eval_on_selector_all(
            "#campaign-select option", "os => os.map(o => o.value)")
        assert errors == []
    finally:
        ctx.close()
