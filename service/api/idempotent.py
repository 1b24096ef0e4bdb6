"""The ``Idempotency-Key`` header of the creating POSTs, over :mod:`service.idempotency`.

A route takes :data:`IdempotencyKey`, calls :func:`begin` with its parsed body once the caller
is known, returns :func:`replayed` for a :class:`~service.idempotency.Replay`, and otherwise
does its work, calls :func:`record` with its answer and commits.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Header, HTTPException, Request, Response, status
from pydantic import AfterValidator, BaseModel
from pydantic_core import PydanticCustomError
from sqlalchemy.orm import Session

from service.db.models import Project
from service.idempotency import (
    Claim,
    KeyInProgress,
    KeyReused,
    Replay,
    claim,
    key_problem,
    request_hash,
)
from service.schemas.common import Message


def _valid_key(key: str | None) -> str | None:
    if key is not None and (why := key_problem(key)) is not None:
        raise PydanticCustomError("idempotency_key", why)
    return key


IdempotencyKey = Annotated[str | None, Header(
    alias="Idempotency-Key",
    description="retry-safe request: the same key with the same request answers 200 with the "
                "first answer (nothing is done again); with another body or endpoint 409. "
                "1 to 200 printable ASCII characters, per project"), AfterValidator(_valid_key)]


def responses(model: type[BaseModel], created: str = "") -> dict[int | str, dict[str, Any]]:
    """The OpenAPI entries of a route taking :data:`IdempotencyKey`: 200 (replay, and what
    ``created`` says) and 409."""
    also = f"; or {created}" if created else ""
    return {200: {"model": model, "description": "a replay of an Idempotency-Key: the first "
                                                  f"request's answer, its original body{also}"},
            409: {"model": Message, "description": "Idempotency-Key already used for another "
                                                    "request (another body or endpoint)"}}


def begin(session: Session, request: Request, project: Project, key: str | None,
          body: Any = None) -> Replay | Claim | None:
    """Claim ``key`` for this request (``body``: its parsed, JSON-able body), or the replay;
    None without a key. 409 for a key used for another request."""
    if key is None:
        return None
    digest = request_hash(request.method, request.url.path,
                          list(request.query_params.multi_items()), body)
    try:
        return claim(session, project_id=project.id, key=key, method=request.method,
                     path=request.url.path, digest=digest)
    except (KeyReused, KeyInProgress) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None


def replayed(replay: Replay, response: Response) -> dict[str, Any]:
    """The stored answer, as 200."""
    response.status_code = status.HTTP_200_OK
    return replay.body


def record(claimed: Claim | Replay | None, status_code: int, body: BaseModel) -> None:
    """Store the answer of a claimed key (no-op without a key)."""
    if isinstance(claimed, Claim):
        claimed.answer(status_code, body.model_dump(mode="json"))
