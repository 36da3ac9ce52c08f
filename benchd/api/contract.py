"""The REST contract's plumbing: short operation ids, the router that answers exactly the
fields a handler returned, and an OpenAPI document that validates as 3.1.

Operation ids are ``<tag>_<route name>`` (``campaigns_create``, ``datasets_action``): every
route declares its name, the router its resource tag, and docs/api.md lists them all; a
client generated from ``/openapi.json`` gets them as its function names.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute


def operation_id(route: APIRoute) -> str:
    """``<first tag>_<route name>``: short, stable across path or function renames."""
    tag = route.tags[0] if route.tags else "api"
    return f"{tag}_{route.name}"


class Router(APIRouter):
    """An APIRouter whose routes answer exactly the keys the handler returned.

    A response model validates the answer and documents every field; fields the handler
    left out (a dataset's ``live`` once it is no longer active, a solve's verdict figures
    before it is done) stay out of the JSON instead of appearing as null, so the answers
    are the same objects they were before the models existed.
    """

    def add_api_route(self, path: str, endpoint: Callable[..., Any], **kw: Any) -> None:
        # (APIRouter's decorators always pass the keyword, False by default: set, not default)
        kw["response_model_exclude_unset"] = True
        super().add_api_route(path, endpoint, **kw)


EVENT_STREAM = "text/event-stream"


def _sse_as_31(doc: dict[str, Any]) -> None:
    """FastAPI describes a server-sent-event route with ``itemSchema`` (an OpenAPI 3.2
    keyword) inside a 3.1 document, which then fails validation.  In 3.1 the stream is a
    string; the per-event schema is kept as the ``x-item-schema`` extension."""
    for ops in doc.get("paths", {}).values():
        for op in ops.values():
            for resp in op.get("responses", {}).values():
                media = resp.get("content", {}).get(EVENT_STREAM)
                if media is None or "itemSchema" not in media:
                    continue
                item = media.pop("itemSchema")
                media["schema"] = {"type": "string", "description": (
                    "a stream of server-sent events: 'event: <class>', 'data: <one JSON "
                    "object>', 'id: <seq>' (docs/api.md, Live stream)")}
                media["x-item-schema"] = item


def install_openapi(app: FastAPI) -> None:
    """``app.openapi`` builds (once) a document that validates as OpenAPI 3.1."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            doc = get_openapi(title=app.title, version=app.version, summary=app.summary,
                              description=app.description, routes=app.routes,
                              openapi_version=app.openapi_version, tags=app.openapi_tags,
                              servers=app.servers)
            doc = copy.deepcopy(doc)
            _sse_as_31(doc)
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
