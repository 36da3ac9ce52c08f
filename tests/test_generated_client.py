"""A test rig's view of the REST contract: a client generated from the served /openapi.json
(openapi-python-client, into a temporary directory) drives a real daemon over HTTP (uvicorn
on loopback, the simulated IMU at an accelerated clock): a dataset from arm to sealed and a
solve to its result, reading every answer through the generated typed models."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn
from helpers.waits import wait_for

from benchd.app import create_app
from benchd.settings import load_settings
from solver.model import Calibration

TOKEN = "client-token-0123456789"
GENERATOR = Path(sys.executable).with_name("openapi-python-client")


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[str]:
    """The daemon on 127.0.0.1 (an ephemeral port), its own simulated IMU 20x fast."""
    settings = load_settings(None, data_dir=tmp_path / "data", token=TOKEN, sim_speed=20.0,
                             sim_rate_hz=100.0, min_rest_s=2.0)
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=0,
                                           log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started, 60)
        port = server.servers[0].sockets[0].getsockname()[1]
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(60)


def generate(url: str, out: Path) -> Any:
    """The client package generated from the served document, imported."""
    spec = out / "openapi.json"
    spec.write_bytes(httpx.get(f"{url}/openapi.json", timeout=60).content)
    env = {**os.environ, "PATH": f"{GENERATOR.parent}{os.pathsep}{os.environ['PATH']}"}
    res = subprocess.run([str(GENERATOR), "generate", "--path", str(spec), "--meta", "none",
                          "--fail-on-warning", "--output-path", str(out / "benchd_client")],
                         capture_output=True, text=True, cwd=out, env=env, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    sys.path.insert(0, str(out))
    importlib.invalidate_caches()
    return importlib.import_module("benchd_client")


@pytest.fixture
def client_package(daemon: str, tmp_path: Path) -> Iterator[Any]:
    pkg = generate(daemon, tmp_path)
    try:
        yield pkg
    finally:
        sys.path.remove(str(tmp_path))
        for name in [n for n in sys.modules if n.split(".")[0] == "benchd_client"]:
            del sys.modules[name]


def test_a_generated_client_drives_a_dataset_and_a_solve(daemon: str,
                                                         client_package: Any) -> None:
    api = importlib.import_module("benchd_client.api")
    models = importlib.import_module("benchd_client.models")
    for sub in ("bench", "campaigns", "datasets", "device", "solves"):
        importlib.import_module(f"benchd_client.api.{sub}")
    ops = {name: importlib.import_module(f"benchd_client.api.{name.split('_')[0]}.{name}")
           for name in ("bench_config", "device_get", "campaigns_create", "campaigns_get",
                        "datasets_create", "datasets_action", "datasets_get",
                        "solves_start", "solves_get")}
    del api
    reader = client_package.Client(base_url=daemon, raise_on_unexpected_status=True,
                                   timeout=httpx.Timeout(60.0))
    bench = client_package.AuthenticatedClient(base_url=daemon, token=TOKEN,
                                               raise_on_unexpected_status=True,
                                               timeout=httpx.Timeout(60.0))

    wait_for(lambda: ops["device_get"].sync(client=reader).samples > 0)
    cfg = ops["bench_config"].sync(client=reader)
    assert isinstance(cfg, models.BenchConfig) and cfg.device.simulated is True
    spec = {**cfg.campaign_template.to_dict(),
            "initial_calibration": Calibration.nominal().to_dict()}
    camp = ops["campaigns_create"].sync(client=bench, body=models.CampaignIn.from_dict(spec))
    assert isinstance(camp, models.CampaignDetail) and camp.id >= 1
    plate = next(iter(camp.plates.to_dict()))

    def view() -> Any:
        return ops["datasets_get"].sync(client=reader, dataset_id=ds.id)

    def act(action: str) -> Any:
        return ops["datasets_action"].sync(client=bench, dataset_id=ds.id,
                                           body=models.ActionIn(action=models.ActionInAction(action)))

    ds = ops["datasets_create"].sync(client=bench, campaign_id=camp.id,
                                     body=models.DatasetIn(plate=plate))
    assert isinstance(ds, models.DatasetView) and ds.state == "armed"
    assert "locked" in ds.allowed_actions
    assert act("locked").state == "plate_start"
    wait_for(lambda: view().state == "ready")
    assert act("unlocked").state == "motion"

    def at_rest_after_motion() -> bool:
        v = view()
        assert v.state == "motion", (v.state, v.reason)
        return bool(v.live.motion_seen and v.live.still)

    wait_for(at_rest_after_motion, 120)
    assert act("locked").state == "plate_stop"
    done = wait_for(lambda: (lambda v: v if v.state != "plate_stop" else None)(view()), 120)
    assert done.state == "complete", done.reason
    assert done.checksum and done.sealed_at and done.n_samples > 0  # sealed
    assert [t.to_state for t in done.transitions] == [
        "plate_start", "ready", "motion", "plate_stop", "complete"]
    got = ops["campaigns_get"].sync(client=reader, campaign_id=camp.id)
    assert [d.id for d in got.datasets] == [ds.id]

    started = ops["solves_start"].sync(client=bench, campaign_id=camp.id,
                                       body=models.SolveIn())
    assert isinstance(started, models.SolveStarted)
    assert [i.sha256 for i in started.inputs] == [done.checksum]
    final = wait_for(lambda: (lambda s: s if s.status in ("done", "failed") else None)(
        ops["solves_get"].sync(client=reader, solve_id=started.id)), 240, 0.2)
    assert final.status == "done", final.error
    result = final.result.to_dict()
    assert result["format"] == "benchd-result/1" and len(result["parameters"]) == 30
