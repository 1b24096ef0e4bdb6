"""Studies: submission (expanded into runs by service.studies), progress, cancellation and
resubmission of failed runs (service.lifecycle). Work is sent only after the commit, from the
outbox (service.outbox)."""

from __future__ import annotations

import uuid
from typing import Annotated

from fastapi import APIRouter, BackgroundTasks, Header, HTTPException, Response, status
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service import repository
from service.api.deps import CurrentProject, Limit, Offset, SessionDep, SettingsDep
from service.api.errors import not_found, problem, unprocessable
from service.db.models import Project, Study
from service.lifecycle import cancel_study, resubmit_failed, study_progress
from service.outbox import dispatch_pending
from service.schemas.common import Page
from service.schemas.studies import (
    ResubmitResult,
    StudyCreate,
    StudyCreated,
    StudyProgress,
    StudyRead,
    StudySummary,
)
from service.studies import submit_study
from service.study_spec import StudySpecError

router = APIRouter(prefix="/studies", tags=["studies"])

REUSED_KEY = "Idempotency-Key was already used for a different study"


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


def _same_request(existing: Study, body: StudyCreate) -> bool:
    """Whether ``body`` asks for the study ``existing`` is (a seed drawn at submission for a
    request that left it out counts as the same)."""
    requested = body.spec.model_dump(mode="json")
    stored = dict(existing.spec)
    if requested["space"].get("seed") is None and isinstance(stored.get("space"), dict):
        stored["space"] = {**stored["space"], "seed": None}
    return existing.design_id == body.design_id and stored == requested


def _replay(existing: Study, body: StudyCreate, response: Response) -> StudyCreated:
    """The study an earlier request with the same Idempotency-Key created (200), or 409."""
    if not _same_request(existing, body):
        raise HTTPException(status.HTTP_409_CONFLICT, detail=REUSED_KEY)
    response.status_code = status.HTTP_200_OK
    return StudyCreated.model_validate(existing)


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    summary="Submit a study: a design, a mesh source, an analysis and a parameter space",
    responses={200: {"model": StudyCreated, "description": "replay of an Idempotency-Key"},
               409: {"description": "Idempotency-Key reused with a different body"}},
)
def create_study(
    body: StudyCreate,
    session: SessionDep,
    settings: SettingsDep,
    project: CurrentProject,
    background: BackgroundTasks,
    response: Response,
    idempotency_key: Annotated[str | None, Header(
        alias="Idempotency-Key", min_length=1, max_length=200,
        description="retry-safe submission: the same key returns the same study")] = None,
) -> StudyCreated:
    """Expand the parameter space into runs and queue them. The rows are committed before any
    message leaves the outbox, so a worker (or a client) never sees a missing study."""
    design = repository.get_design(session=session, project_id=project.id,
                                   design_id=body.design_id)
    if design is None:
        raise not_found("design")
    background.add_task(dispatch_pending, settings)
    if idempotency_key is not None:
        existing = repository.get_study_by_idempotency_key(
            session=session, project_id=project.id, key=idempotency_key)
        if existing is not None:
            return _replay(existing, body, response)
    try:
        study = submit_study(session, project_id=project.id, design=design, spec=body.spec,
                             idempotency_key=idempotency_key,
                             chunk_points=settings.sweep_chunk_points)
        session.commit()
    except IntegrityError:
        session.rollback()  # a concurrent request with the same key won
        existing = None if idempotency_key is None else repository.get_study_by_idempotency_key(
            session=session, project_id=project.id, key=idempotency_key)
        if existing is None:
            raise
        return _replay(existing, body, response)
    except StudySpecError as exc:  # the spec does not fit the design; exc.loc names the field
        loc = exc.loc if exc.loc == "design_id" else f"spec.{exc.loc}"
        raise unprocessable([problem(loc, exc.msg)]) from None
    except ValueError as exc:  # SolverInputError included
        raise unprocessable([problem("spec", str(exc))]) from None
    return StudyCreated.model_validate(study)


@router.get("", summary="List the project's studies, newest first")
def list_studies(session: SessionDep, project: CurrentProject, limit: Limit = 100,
                 offset: Offset = 0) -> Page[StudySummary]:
    rows, count = repository.list_studies(session=session, project_id=project.id, limit=limit,
                                          offset=offset)
    return Page[StudySummary](data=[StudySummary.model_validate(r) for r in rows], count=count)


@router.get("/{study_id}", summary="Get a study with its progress")
def get_study(study_id: uuid.UUID, session: SessionDep, project: CurrentProject) -> StudyRead:
    return _read(session, _study_or_404(session, project, study_id))


@router.post("/{study_id}/cancel", summary="Cancel a study (running runs stop cooperatively)")
def cancel(study_id: uuid.UUID, session: SessionDep, settings: SettingsDep,
           project: CurrentProject, background: BackgroundTasks) -> StudyRead:
    """Queued runs are cancelled now, running runs at their next chunk boundary; a study
    that has ended is left as it is."""
    study = _study_or_404(session, project, study_id)
    cancel_study(session, study)
    session.commit()
    background.add_task(dispatch_pending, settings)
    return _read(session, study)


@router.post("/{study_id}/resubmit", summary="Queue the study's failed runs again")
def resubmit(study_id: uuid.UUID, session: SessionDep, settings: SettingsDep,
             project: CurrentProject, background: BackgroundTasks) -> ResubmitResult:
    """Failed and failed_resource runs go back to the queue, resuming from their checkpoints;
    a study whose cancellation was requested resubmits nothing."""
    study = _study_or_404(session, project, study_id)
    n = resubmit_failed(session, study)
    session.commit()
    background.add_task(dispatch_pending, settings)
    return ResubmitResult(resubmitted=n)
