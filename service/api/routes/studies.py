"""Studies: submission (expanded into runs by service.studies), progress, cancellation and
resubmission of failed runs (service.lifecycle). Work is sent only after the commit, from the
outbox (service.outbox)."""

from __future__ import annotations

import copy
import uuid
from typing import Annotated, Any

import jsonpatch
import jsonpointer
from fastapi import APIRouter, BackgroundTasks, Body, Request, Response, status
from pydantic import ValidationError
from sqlalchemy.orm import Session

from service import repository, retention
from service.api import idempotent
from service.api.caching import json_model
from service.api.deps import CurrentProject, Limit, Offset, SessionDep, SettingsDep
from service.api.errors import deleted, location, not_found, problem, unprocessable
from service.api.idempotent import IdempotencyKey
from service.db.models import Design, Project, Study
from service.idempotency import Claim, Replay
from service.lifecycle import cancel_study, resubmit_failed, study_progress
from service.outbox import dispatch_pending
from service.schemas.common import Message, Page
from service.schemas.examples import DERIVE_EXAMPLES, STUDY_EXAMPLES
from service.schemas.studies import (
    ResubmitResult,
    StudyCreate,
    StudyCreated,
    StudyDerive,
    StudyProgress,
    StudyRead,
    StudySummary,
)
from service.studies import submit_study
from service.study_spec import StudySpec, StudySpecError

router = APIRouter(prefix="/studies", tags=["studies"])

#: The 409 of a DELETE, documented.
IN_USE = "a run or durability analysis of the study is queued or running"


def _study_or_404(session: Session, project: Project, study_id: uuid.UUID) -> Study:
    study = repository.get_study(session=session, project_id=project.id, study_id=study_id)
    if study is None:
        raise not_found("study")
    return study


def _read(session: Session, study: Study) -> StudyRead:
    counts = study_progress(session, study)
    return StudyRead.model_validate({
        **{k: getattr(study, k) for k in StudyRead.model_fields if k != "progress"},
        "progress": StudyProgress.model_validate(counts)})


def _submitted(session: Session, claimed: Claim | None, project: Project, design: Design,
               spec: StudySpec, idempotency_key: str | None, chunk_points: int, *,
               parent_id: uuid.UUID | None = None) -> StudyCreated:
    """Submit ``spec`` on ``design`` (a spec that does not fit it is a 422 naming the field),
    record the answer under the claimed Idempotency-Key and commit."""
    try:
        study = submit_study(session, project_id=project.id, design=design, spec=spec,
                             idempotency_key=idempotency_key, chunk_points=chunk_points,
                             parent_id=parent_id)
    except StudySpecError as exc:  # the spec does not fit the design; exc.loc names the field
        loc = exc.loc if exc.loc == "design_id" else f"spec.{exc.loc}"
        raise unprocessable([problem(loc, exc.msg)]) from None
    except ValueError as exc:  # SolverInputError included
        raise unprocessable([problem("spec", str(exc))]) from None
    created = StudyCreated.model_validate(study)
    idempotent.record(claimed, status.HTTP_201_CREATED, created)
    session.commit()
    return created


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    summary="Submit a study: a design, a mesh source, an analysis and a parameter space",
    responses=idempotent.responses(StudyCreated),
)
def create_study(
    body: Annotated[StudyCreate, Body(openapi_examples=STUDY_EXAMPLES)],
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    project: CurrentProject,
    background: BackgroundTasks,
    response: Response,
    idempotency_key: IdempotencyKey = None,
) -> StudyCreated:
    """Expand the parameter space into runs and queue them. The rows are committed before any
    message leaves the outbox, so a worker (or a client) never sees a missing study. With an
    ``Idempotency-Key`` a retry of the same request answers 200 with the same study."""
    claimed = idempotent.begin(session, request, project, idempotency_key,
                               body.model_dump(mode="json"))
    if isinstance(claimed, Replay):
        return StudyCreated.model_validate(idempotent.replayed(claimed, response))
    design = repository.get_design(session=session, project_id=project.id,
                                   design_id=body.design_id)
    if design is None:
        raise not_found("design")
    background.add_task(dispatch_pending, settings)
    created = _submitted(session, claimed, project, design, body.spec, idempotency_key,
                         settings.sweep_chunk_points)
    return created


def _patched_spec(parent: Study, body: StudyDerive) -> StudySpec:
    """The parent's spec with ``body.patch`` applied and ``body.name`` set, validated; 422
    naming the failing operation (``patch.<i>``) or the spec field (``spec.<field>``)."""
    spec: Any = copy.deepcopy(parent.spec)
    for i, op in enumerate(body.patch):
        try:
            spec = jsonpatch.JsonPatch([op]).apply(spec)
        except (jsonpatch.JsonPatchException, jsonpointer.JsonPointerException, TypeError,
                KeyError, IndexError, AttributeError, ValueError) as exc:
            where = f"patch.{i}" + (f" ({op.get('op')} {op.get('path')})" if "path" in op else "")
            raise unprocessable([problem(where, str(exc) or type(exc).__name__)]) from None
    if not isinstance(spec, dict):
        raise unprocessable([problem("patch", "the patched spec is not a JSON object")])
    if body.name is not None:
        spec["name"] = body.name
    try:
        return StudySpec.model_validate(spec)
    except ValidationError as exc:
        raise unprocessable([problem("spec." + location(e["loc"], e.get("type", "")), e["msg"])
                             for e in exc.errors()]) from None


@router.post(
    "/{study_id}/derive",
    status_code=status.HTTP_201_CREATED,
    summary="Derive a study: the parent's specification changed by a JSON patch",
    responses=idempotent.responses(StudyCreated),
)
def derive_study(
    study_id: uuid.UUID,
    body: Annotated[StudyDerive, Body(openapi_examples=DERIVE_EXAMPLES)],
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    project: CurrentProject,
    background: BackgroundTasks,
    response: Response,
    idempotency_key: IdempotencyKey = None,
) -> StudyCreated:
    """A new study of the parent's design whose spec is the parent's with the RFC 6902
    ``patch`` applied (and ``name``, if given); it records ``parent_id``. Its runs whose
    inputs are unchanged reuse the stored results of the parent's (unless the patched spec
    says ``"reuse": false``). 422 names the failing patch operation or spec field, as for a
    submission."""
    claimed = idempotent.begin(session, request, project, idempotency_key,
                               {"study_id": str(study_id), **body.model_dump(mode="json")})
    if isinstance(claimed, Replay):
        return StudyCreated.model_validate(idempotent.replayed(claimed, response))
    parent = _study_or_404(session, project, study_id)
    design = session.get_one(Design, parent.design_id)
    spec = _patched_spec(parent, body)
    background.add_task(dispatch_pending, settings)
    created = _submitted(session, claimed, project, design, spec, idempotency_key,
                         settings.sweep_chunk_points, parent_id=parent.id)
    return created


@router.get("", summary="List the project's studies, newest first")
def list_studies(session: SessionDep, project: CurrentProject, limit: Limit = 100,
                 offset: Offset = 0) -> Page[StudySummary]:
    rows, count = repository.list_studies(session=session, project_id=project.id, limit=limit,
                                          offset=offset)
    return Page[StudySummary](data=[StudySummary.model_validate(r) for r in rows], count=count)


@router.get("/{study_id}", summary="Get a study with its progress", response_model=StudyRead,
            responses={304: {"description": "unchanged since the ETag given in If-None-Match"}})
def get_study(study_id: uuid.UUID, request: Request, session: SessionDep,
              project: CurrentProject) -> Response:
    """The study and its runs per state; with an ETag (``If-None-Match`` answers 304 while
    nothing changed, so a client polling for progress costs little)."""
    return json_model(request, _read(session, _study_or_404(session, project, study_id)))


@router.delete("/{study_id}", status_code=status.HTTP_204_NO_CONTENT, response_class=Response,
               summary="Delete a study with its runs, results and durability analyses",
               responses={409: {"model": Message, "description": IN_USE}})
def delete_study(study_id: uuid.UUID, session: SessionDep, project: CurrentProject
                 ) -> Response:
    """The study, its runs, summary rows, tooth histories (and their array blobs) and
    durability analyses go in one transaction. Refused (409) while a run or an analysis of it
    is queued or running: cancel the study and wait until it has ended."""
    study = _study_or_404(session, project, study_id)
    return deleted(session, lambda: retention.delete_study(session, study))


@router.post("/{study_id}/cancel", summary="Cancel a study (running runs stop cooperatively)",
             responses=idempotent.responses(StudyRead))
def cancel(study_id: uuid.UUID, request: Request, session: SessionDep, settings: SettingsDep,
           project: CurrentProject, background: BackgroundTasks, response: Response,
           idempotency_key: IdempotencyKey = None) -> StudyRead:
    """Queued runs are cancelled now, running runs at their next chunk boundary; a study
    that has ended is left as it is."""
    claimed = idempotent.begin(session, request, project, idempotency_key)
    if isinstance(claimed, Replay):
        return StudyRead.model_validate(idempotent.replayed(claimed, response))
    study = _study_or_404(session, project, study_id)
    cancel_study(session, study)
    session.flush()
    answer = _read(session, study)
    idempotent.record(claimed, status.HTTP_200_OK, answer)
    session.commit()
    background.add_task(dispatch_pending, settings)
    return answer


@router.post("/{study_id}/resubmit", summary="Queue the study's failed runs again",
             responses=idempotent.responses(ResubmitResult))
def resubmit(study_id: uuid.UUID, request: Request, session: SessionDep, settings: SettingsDep,
             project: CurrentProject, background: BackgroundTasks, response: Response,
             idempotency_key: IdempotencyKey = None) -> ResubmitResult:
    """Failed and failed_resource runs go back to the queue, resuming from their checkpoints;
    a study whose cancellation was requested resubmits nothing. With an ``Idempotency-Key``
    a retry answers the first call's count and queues nothing again."""
    claimed = idempotent.begin(session, request, project, idempotency_key)
    if isinstance(claimed, Replay):
        return ResubmitResult.model_validate(idempotent.replayed(claimed, response))
    study = _study_or_404(session, project, study_id)
    answer = ResubmitResult(resubmitted=resubmit_failed(session, study))
    idempotent.record(claimed, status.HTTP_200_OK, answer)
    session.commit()
    background.add_task(dispatch_pending, settings)
    return answer
