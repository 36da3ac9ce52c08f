"""People's tokens over REST (role admin): add (the token is in the answer, once), list,
revoke.  ``benchd token add|list|revoke`` does the same on the database directly (how the
first admin token of a lab is made)."""

from __future__ import annotations

from typing import Any

from fastapi import Request, status
from pydantic import BaseModel, ConfigDict, Field

from benchd.api.contract import Router
from benchd.api.schemas import TokenCreated, TokenRow
from benchd.auth import token_store
from benchd.deps import Actor, Id

router = Router(tags=["tokens"])


class TokenIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=100, description="the person")
    roles: list[str] = Field(min_length=1, max_length=4,
                             description="technician, engineer, quality_manager, admin")


@router.post("/api/tokens", status_code=status.HTTP_201_CREATED, name="create",
             response_model=TokenCreated)
def add_token(body: TokenIn, request: Request, actor: Actor) -> dict[str, Any]:
    row, token = token_store(request).add(body.name, body.roles, actor)
    return {**row, "token": token,
            "note": "the token is shown this once; only its argon2 hash is kept"}


@router.get("/api/tokens", name="list", response_model=list[TokenRow])
def list_tokens(request: Request, actor: Actor) -> list[dict[str, Any]]:
    return token_store(request).list()


@router.post("/api/tokens/{token_id}/revoke", name="revoke", response_model=TokenRow)
def revoke_token(token_id: Id, request: Request, actor: Actor) -> dict[str, Any]:
    return token_store(request).revoke(token_id, actor)
