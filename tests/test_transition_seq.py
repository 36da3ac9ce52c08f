"""Transition sequence numbers: every dataset snapshot carries ``transition_seq``, the number of
transitions the dataset has made (0 while armed), the same whichever way it travels: the
``dataset`` events of the live stream, GET /api/datasets/{id}, the answers of the actions, the
bench snapshot of a new stream's ``hello``, and the dataset lists.  The page keeps the highest
(dataset id, transition_seq) it has seen (web/js/dataset.js), so the number must grow with
every transition and name one state.  The stored-later case (a final state decided while the
database could not be written) is in test_faults_disk.py."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from typing import Any

from conftest import AUTH

from benchd.protocol import DatasetProtocol, Stillness
from solver.model import Calibration

BACKENDS = ("sqlite", "postgresql")


def test_the_protocol_counts_its_transitions() -> None:
    p = DatasetProtocol("level")
    assert p.snapshot()["transition_seq"] == 0
    p.action("locked", 1.0)
    p.handle(Stillness(1.0, True, 0.0), 1.0)
    assert p.snapshot()["state"] == "plate_start" and p.snapshot()["transition_seq"] == 1
    p.handle(Stillness(7.0, True, 6.0), 2.0)  # the start rest (5 s) is satisfied
    assert p.snapshot()["state"] == "ready" and p.snapshot()["transition_seq"] == 2
    p.action("abort", 3.0)
    snap = p.snapshot()
    assert snap["state"] == "aborted" and snap["transition_seq"] == 3 == len(snap["transitions"])


class _Stream:
    """The hub's ``dataset`` events, read as an SSE client reads them (its own queue)."""

    def __init__(self, hub: Any) -> None:
        self.events: list[dict] = []
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run(hub)), daemon=True)
        self._thread.start()
        assert self._ready.wait(10)

    async def _run(self, hub: Any) -> None:
        sub = hub.subscribe(maxlen=100_000)
        self._ready.set()
        try:
            while not self._stop.is_set():
                for ev in await sub.get(timeout=0.1):
                    if ev.cls == "dataset":
                        self.events.append(json.loads(ev.data))
        finally:
            hub.unsubscribe(sub)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10)


def _wait(fn: Any, timeout: float = 60.0) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if v := fn():
            return v
        time.sleep(0.05)
    raise AssertionError(f"condition not met within {timeout} s")


def test_every_way_a_snapshot_travels_carries_the_same_number(make_client: Any) -> None:
    c = make_client(sim_rate_hz=100.0, sim_speed=8.0)
    bench = c.app.state.bench
    _wait(lambda: c.get("/api/device").json()["connected"], 30)
    t = c.get("/api/bench/config").json()["campaign_template"]
    cid = c.post("/api/campaigns", headers=AUTH, json={
        **t, "initial_calibration": Calibration.nominal().to_dict()}).json()["id"]
    stream = _Stream(bench.hub)
    try:
        armed = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": next(iter(t["plates"]))},
                       headers=AUTH).json()
        did = armed["id"]
        assert (armed["state"], armed["transition_seq"]) == ("armed", 0)
        assert bench.snapshot()["active"]["transition_seq"] == 0  # the hello of a new stream
        seen: dict[str, set[int]] = {}  # state -> numbers it was seen with, by any way

        def note(state: str, seq: int) -> None:
            seen.setdefault(state, set()).add(seq)

        r = c.post(f"/api/datasets/{did}/actions", json={"action": "locked"}, headers=AUTH)
        assert r.status_code == 200, r.text
        note(r.json()["state"], r.json()["transition_seq"])

        def ready() -> bool:
            d = c.get(f"/api/datasets/{did}").json()
            note(d["state"], d["transition_seq"])
            note(d["live"]["state"], d["live"]["transition_seq"])
            return d["state"] == "ready"

        _wait(ready)
        rows = c.get(f"/api/datasets?campaign_id={cid}").json()
        assert [(x["state"], x["transition_seq"]) for x in rows] == [("ready", 2)]
        detail = c.get(f"/api/campaigns/{cid}").json()["datasets"]
        assert [(x["state"], x["transition_seq"]) for x in detail] == [("ready", 2)]
        assert bench.snapshot()["active"]["transition_seq"] == 2
        r = c.post(f"/api/datasets/{did}/actions", json={"action": "abort"}, headers=AUTH).json()
        assert (r["state"], r["transition_seq"]) == ("aborted", 3)
        d = c.get(f"/api/datasets/{did}").json()
        assert (d["state"], d["transition_seq"]) == ("aborted", 3)
        assert [x["seq"] for x in d["transitions"]] == [1, 2, 3]  # the stored numbering
        rows = c.get(f"/api/datasets?campaign_id={cid}").json()
        assert [(x["state"], x["transition_seq"]) for x in rows] == [("aborted", 3)]
        _wait(lambda: any(e["state"] == "aborted" for e in stream.events), 10)
    finally:
        stream.close()
    mine = [e for e in stream.events if e["id"] == did]
    for e in mine:
        note(e["state"], e["transition_seq"])
    # One number per state, one state per number, growing with every transition.
    assert {s: sorted(n) for s, n in seen.items()} == {
        "armed": [0], "plate_start": [1], "ready": [2], "aborted": [3]}, seen
    nums = [e["transition_seq"] for e in mine]
    assert nums == sorted(nums) and nums[0] == 0 and nums[-1] == 3, nums
