"""Designs: validated gear-pair descriptions, deduplicated by canonical content hash."""

from __future__ import annotations

import uuid
from typing import Annotated

from fastapi import APIRouter, Body, Response, status

from service import repository
from service.api.deps import CurrentProject, Limit, Offset, SessionDep
from service.api.errors import not_found
from service.schemas.common import Page
from service.schemas.designs import DesignRead
from solver.design import Design

router = APIRouter(prefix="/designs", tags=["designs"])


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    summary="Create a design (idempotent: the same design returns the same resource)",
    responses={200: {"model": DesignRead, "description": "the same design existed already"}},
)
def create_design(
    design: Annotated[Design, Body(description="the design, SI units (solver.design.Design)")],
    session: SessionDep,
    project: CurrentProject,
    response: Response,
) -> DesignRead:
    """Validate and store a design. Its canonical content hash (sha256 of the validated JSON,
    keys sorted, floats as repr) identifies it within the project: posting an equal design
    again answers 200 with the existing resource instead of 201."""
    row, created = repository.get_or_create_design(session=session, project_id=project.id,
                                                   design=design)
    session.commit()
    if not created:
        response.status_code = status.HTTP_200_OK
    return DesignRead.model_validate(row)


@router.get("", summary="List the project's designs, newest first")
def list_designs(session: SessionDep, project: CurrentProject, limit: Limit = 100,
                 offset: Offset = 0) -> Page[DesignRead]:
    rows, count = repository.list_designs(session=session, project_id=project.id, limit=limit,
                                          offset=offset)
    return Page[DesignRead](data=[DesignRead.model_validate(r) for r in rows], count=count)


@router.get("/{design_id}", summary="Get a design")
def get_design(design_id: uuid.UUID, session: SessionDep, project: CurrentProject
               ) -> DesignRead:
    row = repository.get_design(session=session, project_id=project.id, design_id=design_id)
    if row is None:
        raise not_found("design")
    return DesignRead.model_validate(row)
