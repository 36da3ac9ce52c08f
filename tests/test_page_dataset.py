"""The page keeps the newest dataset snapshot by (dataset id, transition_seq) (web/js/dataset.js):
a late answer about the previous dataset never replaces the next one on the bench card.  The
races within one dataset (an older state answered late) are test_web_page.py's test_1_d and
test_1_e; the daemon's numbering is test_transition_seq.py."""

from __future__ import annotations

from test_web_page import (  # noqa: F401  (module fixtures)
    Api,
    Daemon,
    _hold_next_poll,
    _open,
    _template_campaign,
    api,
    browser,
    daemon,
)


def test_a_late_answer_about_the_previous_dataset_never_replaces_the_next(
        browser: object, daemon: Daemon, api: Api) -> None:  # noqa: F811 (fixtures)
    """The poll's GET of dataset 1, sent while it was armed, is answered after it was aborted
    and dataset 2 armed: the card stays on dataset 2 (the page that compared states only
    within one dataset showed dataset 1 armed again, with its buttons)."""
    a = _template_campaign(api)
    plate = next(iter(api.get(f"/api/campaigns/{a}")["plates"]))
    did = api.post(f"/api/campaigns/{a}/datasets", {"plate": plate})["id"]
    did2 = None
    pg = _open(browser, daemon)
    p = pg.page
    path = f"/api/datasets/{did}"
    asked: list[object] = []  # every GET of dataset 1 the page sent, held or not
    p.on("request", lambda r: asked.append(r) if r.url.endswith(path) else None)
    try:
        p.wait_for_function(f"document.getElementById('ds-id').textContent === 'ds{did:04d}'"
                            " && document.getElementById('state').dataset.state === 'armed'",
                            timeout=30000)
        route, armed = _hold_next_poll(p, did, "armed")  # delivered once dataset 2 is shown
        api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
        did2 = api.post(f"/api/campaigns/{a}/datasets", {"plate": plate})["id"]
        p.wait_for_function(f"document.getElementById('ds-id').textContent === 'ds{did2:04d}'"
                            " && document.getElementById('state').dataset.state === 'armed'",
                            timeout=30000)
        p.evaluate("""() => { window.__cards = [];
            const note = () => window.__cards.push(document.getElementById('ds-id').textContent
                + ' ' + document.getElementById('state').dataset.state);
            for (const id of ['ds-id', 'state']) new MutationObserver(note).observe(
                document.getElementById(id), {attributes: true, childList: true,
                                              characterData: true, subtree: true}); }""")
        route.fulfill(response=armed)
        # Every answer about dataset 1 has been read by the page (the held one included).
        p.wait_for_function("([path, n]) => (__probe.answers[path] ?? 0) >= n",
                            arg=[path, len(asked)], timeout=30000)
        p.evaluate("() => new Promise((r) => setTimeout(r, 300))")
        cards = p.evaluate("window.__cards")
        assert set(cards) <= {f"ds{did2:04d} armed"}, cards
        assert p.text_content("#ds-id") == f"ds{did2:04d}"
        assert p.get_attribute("#state", "data-state") == "armed"
        assert p.is_enabled("#act-locked") and p.is_disabled("#arm-btn")
        assert pg.errors == []
    finally:
        pg.close()
        for x in (did, did2):
            if x is not None and api.get(f"/api/datasets/{x}")["state"] == "armed":
                api.post(f"/api/datasets/{x}/actions", {"action": "abort"})
