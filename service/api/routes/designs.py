"""Designs: validated gear-pair descriptions, deduplicated by canonical content hash."""

from __future__ import annotations

import uuid
from typing import Annotated

from fastapi import APIRouter, Body, Request, Response, status

from service import repository, retention
from service.api import idempotent
from service.api.deps import CurrentProject, Limit, Offset, SessionDep
from service.api.errors import deleted, not_found
from service.api.idempotent import IdempotencyKey
from service.idempotency import Replay
from service.schemas.common import Message, Page
from service.schemas.designs import DesignRead, DesignSummary
from service.schemas.examples import DESIGN_EXAMPLES
from solver.design import Design

router = APIRouter(prefix="/designs", tags=["designs"])

#: The 409 of a DELETE, documented.
IN_USE = "queued or running work uses the resource (the detail says which)"


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    summary="Create a design (idempotent: the same design returns the same resource)",
    responses=idempotent.responses(DesignRead, "the same design existed already"),
)
def create_design(
    design: Annotated[Design, Body(description="the design, SI units (solver.design.Design)",
                                   openapi_examples=DESIGN_EXAMPLES)],
    request: Request,
    session: SessionDep,
    project: CurrentProject,
    response: Response,
    idempotency_key: IdempotencyKey = None,
) -> DesignRead:
    """Validate and store a design. Its canonical content hash (sha256 of the validated JSON,
    keys sorted, floats as repr) identifies it within the project: posting an equal design
    again answers 200 with the existing resource instead of 201."""
    claimed = idempotent.begin(session, request, project, idempotency_key,
                               design.model_dump(mode="json"))
    if isinstance(claimed, Replay):
        return DesignRead.model_validate(idempotent.replayed(claimed, response))
    row, created = repository.get_or_create_design(session=session, project_id=project.id,
                                                   design=design)
    answer = DesignRead.model_validate(row)
    code = status.HTTP_201_CREATED if created else status.HTTP_200_OK
    idempotent.record(claimed, code, answer)
    session.commit()
    response.status_code = code
    return answer


@router.get("", summary="List the project's designs (summaries without bodies), newest first")
def list_designs(session: SessionDep, project: CurrentProject, limit: Limit = 100,
                 offset: Offset = 0) -> Page[DesignSummary]:
    """Summaries without the design bodies, so a page stays small (at most ``limit`` × about
    400 bytes) however large the designs are; ``GET /designs/{design_id}`` returns a body."""
    rows, count = repository.list_designs(session=session, project_id=project.id, limit=limit,
                                          offset=offset)
    return Page[DesignSummary](data=[DesignSummary.model_validate(r) for r in rows],
                               count=count)


@router.get("/{design_id}", summary="Get a design")
def get_design(design_id: uuid.UUID, session: SessionDep, project: CurrentProject
               ) -> DesignRead:
    row = repository.get_design(session=session, project_id=project.id, design_id=design_id)
    if row is None:
        raise not_found("design")
    return DesignRead.model_validate(row)


@router.delete("/{design_id}", status_code=status.HTTP_204_NO_CONTENT, response_class=Response,
               summary="Delete a design with its studies, results and LTCA datasets",
               responses={409: {"model": Message, "description": IN_USE}})
def delete_design(design_id: uuid.UUID, session: SessionDep, project: CurrentProject
                  ) -> Response:
    """Everything made from the design goes in one transaction: its studies with their runs,
    results, tooth histories and durability analyses, its LTCA datasets, and the array blobs
    nothing references any more. Refused (409) while one of its studies has queued or running
    work: cancel it first."""
    row = repository.get_design(session=session, project_id=project.id, design_id=design_id)
    if row is None:
        raise not_found("design")
    return deleted(session, lambda: retention.delete_design(session, row))
