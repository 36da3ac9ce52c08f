"""The served OpenAPI document is a contract a test-rig author can generate a client from:
it validates (openapi-spec-validator), every JSON success answer has a schema with its
fields, and the operation ids are the short, stable ones that docs/api.md lists."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from openapi_spec_validator import validate

from benchd.app import create_app
from benchd.settings import load_settings

DOCS = Path(__file__).resolve().parent.parent / "docs" / "api.md"


@pytest.fixture(scope="module")
def doc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    app = create_app(load_settings(None, data_dir=tmp_path_factory.mktemp("openapi")))
    r = TestClient(app).get("/openapi.json")  # served without the lifespan: no bench needed
    assert r.status_code == 200
    return r.json()


def _resolve(doc: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        schema = doc["components"]["schemas"][name]
    return schema


def test_the_served_document_validates(doc: dict[str, Any]) -> None:
    validate(doc)  # raises with the path of the first error
    stream = doc["paths"]["/api/events"]["get"]["responses"]["200"]["content"]
    assert stream["text/event-stream"]["schema"]["type"] == "string"


def test_every_json_answer_has_a_schema_with_its_fields(doc: dict[str, Any]) -> None:
    untyped = []
    n = 0
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for code, resp in op["responses"].items():
                media = resp.get("content", {}).get("application/json")
                if not code.startswith("2") or media is None:
                    continue
                n += 1
                schema = _resolve(doc, media["schema"])
                if schema.get("type") == "array":
                    schema = _resolve(doc, schema["items"])
                if not schema.get("properties"):
                    untyped.append(f"{method.upper()} {path} {code}")
    assert n >= 30, n
    assert untyped == []


def test_operation_ids_are_short_and_listed_in_the_docs(doc: dict[str, Any]) -> None:
    ids = {op["operationId"]: f"{m.upper()} {p}" for p, ops in doc["paths"].items()
           for m, op in ops.items()}
    assert len(ids) == sum(len(ops) for ops in doc["paths"].values())  # unique
    bad = [i for i in ids if not re.fullmatch(r"[a-z]+_[a-z0-9_]{2,24}", i)]
    assert bad == []
    assert ids["campaigns_create"] == "POST /api/campaigns"
    assert ids["datasets_action"] == "POST /api/datasets/{dataset_id}/actions"
    # docs/api.md: a table of `operation id` | method path, every id once
    listed = dict(re.findall(r"^\| `([a-z0-9_]+)` \| (\w+ \S+) \|", DOCS.read_text(), re.M))
    assert listed == ids
