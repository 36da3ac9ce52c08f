"""Security: the token on every mutating route (walked from the OpenAPI schema), compared in
constant time, never logged; downloads only by known id; 127.0.0.1 by default; CORS off
unless configured."""

from __future__ import annotations

import logging
import secrets

import pytest

from benchd.settings import Settings, load_settings

TOKEN = "sec-token-0123456789-abcdef"
MUTATING = {"post", "put", "patch", "delete"}


@pytest.fixture
def client(make_client):
    return make_client(token=TOKEN, sim_rate_hz=100.0)


def _concrete(path: str) -> str:
    return path.replace("{campaign_id}", "1").replace("{dataset_id}", "1").replace(
        "{solve_id}", "1")


def test_every_mutating_route_needs_the_token(client):
    paths = client.app.openapi()["paths"]
    routes = [(m, p) for p, ops in paths.items() for m in ops if m in MUTATING]
    assert len(routes) >= 5  # campaigns, import, datasets, actions, solves, cancel
    for method, path in routes:
        for headers in ({}, {"Authorization": "Bearer wrong-token-xxxxxxxx"},
                        {"Authorization": f"Basic {TOKEN}"},
                        {"Authorization": f"Bearer {TOKEN[:-1]}"}):
            r = client.request(method.upper(), _concrete(path), headers=headers, json={})
            assert r.status_code == 401, (method, path, headers, r.status_code, r.text)
            assert r.json()["detail"] and r.headers["www-authenticate"] == "Bearer"
        # The schema says so too, so clients know.
        assert paths[path][method].get("security"), (method, path)


def test_token_compared_in_constant_time(client, monkeypatch):
    seen = []
    orig = secrets.compare_digest

    def spy(a, b):
        seen.append((a, b))
        return orig(a, b)

    monkeypatch.setattr(secrets, "compare_digest", spy)
    r = client.post("/api/campaigns", json={}, headers={"Authorization": "Bearer nope-nope-nope"})
    assert r.status_code == 401
    assert seen and seen[-1][1] == TOKEN.encode()


def test_token_is_never_logged(client, caplog, capfd):
    caplog.set_level(logging.DEBUG)
    for h in ({"Authorization": f"Bearer {TOKEN}"}, {"Authorization": f"Bearer {TOKEN}x"}):
        client.post("/api/campaigns", json={"bad": 1}, headers=h)
        client.post("/api/datasets/1/actions", json={"action": "abort"}, headers=h)
    client.get(f"/?token={TOKEN}")
    client.get("/api/health")
    # httpx/httpcore records are this test's client logging its own request URL.
    text = "\n".join(r.getMessage() + str(r.args) for r in caplog.records
                     if not r.name.startswith(("httpx", "httpcore")))
    assert any(r.name.startswith("httpx") for r in caplog.records)  # capture was live
    out, err = capfd.readouterr()
    assert TOKEN not in text and TOKEN not in out and TOKEN not in err
    audit = client.app.state.storage.list_audit(limit=1000)
    assert TOKEN not in repr(audit)


@pytest.mark.parametrize("path", [
    "/api/datasets/999/samples.csv",
    "/api/datasets/..%2F..%2Fetc%2Fpasswd/samples.csv",
    "/api/datasets/0/samples.csv",
    "/api/solves/999/certificate.html",
    "/api/campaigns/999/export",
    "/../pyproject.toml",
    "/%2e%2e/pyproject.toml",
    "/..%2Fbenchd%2Fsettings.py",
])
def test_downloads_only_by_known_id(client, path):
    r = client.get(path)
    assert r.status_code in (404, 422), (path, r.status_code)
    assert "[tool.pytest" not in r.text and "BaseSettings" not in r.text


def test_default_bind_is_localhost(monkeypatch):
    for k in ("BENCHD_HOST", "BENCHD_PORT"):
        monkeypatch.delenv(k, raising=False)
    assert Settings.model_fields["host"].default == "127.0.0.1"
    assert load_settings(None).host == "127.0.0.1"


def test_cors_off_unless_configured(make_client, tmp_path):
    origin = {"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"}
    c = make_client(data_dir=tmp_path / "a", token=TOKEN, sim_rate_hz=100.0)
    assert "access-control-allow-origin" not in c.get("/api/health", headers=origin).headers
    r = c.options("/api/campaigns", headers=origin)
    assert "access-control-allow-origin" not in r.headers
    c = make_client(data_dir=tmp_path / "b", token=TOKEN, sim_rate_hz=100.0,
                    cors_origins=["http://lab.example"])
    ok = {**origin, "Origin": "http://lab.example"}
    r = c.options("/api/campaigns", headers=ok)
    assert r.headers.get("access-control-allow-origin") == "http://lab.example"
    r = c.options("/api/campaigns", headers=origin)
    assert r.headers.get("access-control-allow-origin") != "http://evil.example"
