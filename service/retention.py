"""Deleting designs, LTCA datasets and studies with everything that depends on them, and
pruning the data of old cancelled studies (``hypodyn admin prune``).

A deletion is one transaction that the caller commits: the rows of the resource and of its
dependants (runs, summary rows, tooth histories, durability analyses with their tables,
synthesized mesh parameters), then the array blobs that nothing references any more. Work that
is still live blocks it: a study whose runs or durability analyses are queued or running, a
dataset that such a study computes with, a design with such a study, raise :class:`InUse`
(the API's 409). Rows are deleted explicitly, children first, rather than left to ``ON DELETE
CASCADE``, so that the counts are known and SQLite and PostgreSQL behave the same.
"""

from __future__ import annotations

import uuid
from collections import Counter
from collections.abc import Iterable, Sequence
from datetime import datetime
from typing import Any

from sqlalchemy import ColumnElement, Delete, delete, exists, func, or_, select
from sqlalchemy.orm import InstrumentedAttribute, Session

from service.db import models
from service.lifecycle import (
    LIVE_ANALYSIS_STATES,
    LIVE_RUN_STATES,
    TERMINAL_STUDY_STATES,
    StudyState,
    lock_study,
)

#: Every column that references an array blob: a blob referenced by none is an orphan
#: (tests/service/api/test_delete.py checks this list against the foreign keys of the schema).
BLOB_REFERENCES: tuple[InstrumentedAttribute[uuid.UUID], ...] = (
    models.ToothHistory.blob_id, models.LtcaDataset.raw_blob_id)
#: Ids per ``IN (…)`` list (SQLite allows 32,766 bound parameters per statement).
BATCH = 500


class InUse(Exception):
    """The resource is used by live work; the message says which and what to do."""


#: Rows removed, per table name.
Removed = Counter[str]


def _delete(session: Session, removed: Removed, model: type[models.Base],
            *where: ColumnElement[bool]) -> None:
    statement: Delete = delete(model).where(*where)
    result = session.execute(statement.execution_options(synchronize_session=False))
    removed[model.__tablename__] += int(getattr(result, "rowcount", 0) or 0)


def _batches(ids: Sequence[uuid.UUID]) -> Iterable[Sequence[uuid.UUID]]:
    for start in range(0, len(ids), BATCH):
        yield ids[start:start + BATCH]


def _unreferenced() -> ColumnElement[bool]:
    """Blobs no column of :data:`BLOB_REFERENCES` points to."""
    return ~or_(*(exists().where(column == models.ArrayBlob.id) for column in BLOB_REFERENCES))


def delete_blobs_if_unreferenced(session: Session, blob_ids: Sequence[uuid.UUID],
                                 removed: Removed) -> None:
    """Delete those of ``blob_ids`` that nothing references any more."""
    for batch in _batches(sorted(set(blob_ids))):
        _delete(session, removed, models.ArrayBlob, models.ArrayBlob.id.in_(batch), _unreferenced())


def orphaned_blobs(session: Session) -> list[uuid.UUID]:
    """Ids of the array blobs nothing references."""
    return list(session.scalars(select(models.ArrayBlob.id).where(_unreferenced())))


# --------------------------------------------------------------------------------------------
# What is live
# --------------------------------------------------------------------------------------------


def live_work(session: Session, study_ids: Sequence[uuid.UUID]) -> str | None:
    """Why the studies cannot be deleted now (the first one with live work), or None."""
    for batch in _batches(list(study_ids)):
        study = session.execute(select(models.Study.id, models.Study.state).where(
            models.Study.id.in_(batch),
            models.Study.state.not_in([s.value for s in TERMINAL_STUDY_STATES])).limit(1)).first()
        if study is not None:
            return f"study {study.id} is {study.state}"
        run = session.execute(select(models.Run.study_id, models.Run.state).where(
            models.Run.study_id.in_(batch),
            models.Run.state.in_([s.value for s in LIVE_RUN_STATES])).limit(1)).first()
        if run is not None:
            return f"study {run.study_id} has a {run.state} run"
        analysis = session.execute(select(models.DurabilityAnalysis.id,
                                          models.DurabilityAnalysis.state).where(
            models.DurabilityAnalysis.study_id.in_(batch),
            models.DurabilityAnalysis.state.in_([s.value for s in LIVE_ANALYSIS_STATES])
        ).limit(1)).first()
        if analysis is not None:
            return f"durability analysis {analysis.id} is {analysis.state}"
    return None


def _mesh_dataset(spec: dict[str, Any]) -> str | None:
    mesh = spec.get("mesh")
    return str(mesh.get("ltca_dataset_id")) if isinstance(mesh, dict) else None


# --------------------------------------------------------------------------------------------
# Deleting
# --------------------------------------------------------------------------------------------


def _delete_studies(session: Session, study_ids: Sequence[uuid.UUID], removed: Removed) -> None:
    """The studies and every row under them, then their blobs nothing else references."""
    blob_ids: list[uuid.UUID] = []
    for batch in _batches(list(study_ids)):
        runs = select(models.Run.id).where(models.Run.study_id.in_(batch))
        analyses = select(models.DurabilityAnalysis.id).where(
            models.DurabilityAnalysis.study_id.in_(batch))
        blob_ids += session.scalars(select(models.ToothHistory.blob_id).where(
            models.ToothHistory.run_id.in_(runs)))
        _delete(session, removed, models.DurabilityKv,
                models.DurabilityKv.analysis_id.in_(analyses)
                | models.DurabilityKv.run_id.in_(runs))
        _delete(session, removed, models.DurabilityDamage,
                models.DurabilityDamage.analysis_id.in_(analyses))
        _delete(session, removed, models.DurabilityAnalysis,
                models.DurabilityAnalysis.study_id.in_(batch))
        _delete(session, removed, models.ToothHistory, models.ToothHistory.run_id.in_(runs))
        _delete(session, removed, models.RunPoint, models.RunPoint.run_id.in_(runs))
        _delete(session, removed, models.Run, models.Run.study_id.in_(batch))
        _delete(session, removed, models.Study, models.Study.id.in_(batch))
    delete_blobs_if_unreferenced(session, blob_ids, removed)


def delete_study(session: Session, study: models.Study) -> Removed:
    """Delete ``study`` (locked first) with its runs, results and durability analyses.
    Raises :class:`InUse` while it has live work. Flushes, never commits."""
    locked = lock_study(session, study.id)
    removed: Removed = Counter()
    if locked is None:
        return removed
    reason = live_work(session, [locked.id])
    if reason is not None:
        raise InUse(f"{reason}: cancel the study and wait until it has ended before "
                    "deleting it")
    _delete_studies(session, [locked.id], removed)
    session.expunge(locked)
    return removed


def _lock(session: Session, model: type[models.Base], row_id: uuid.UUID) -> Any:
    query = select(model).where(model.id == row_id).with_for_update()
    return session.scalars(query.execution_options(populate_existing=True)).one_or_none()


def delete_ltca_dataset(session: Session, dataset: models.LtcaDataset) -> Removed:
    """Delete ``dataset`` with its synthesized mesh parameters and its raw blob. Raises
    :class:`InUse` while a live study of its design computes with it. Finished studies keep
    their results (their spec still names the dataset). Flushes, never commits."""
    removed: Removed = Counter()
    locked = _lock(session, models.LtcaDataset, dataset.id)
    if locked is None:
        return removed
    studies = session.execute(select(models.Study.id, models.Study.spec).where(
        models.Study.design_id == locked.design_id)).all()
    users = [sid for sid, spec in studies if _mesh_dataset(spec) == str(locked.id)]
    reason = live_work(session, users)
    if reason is not None:
        raise InUse(f"LTCA dataset {locked.id} is in use: {reason}; cancel the study and "
                    "wait until it has ended before deleting the dataset")
    blob_id = locked.raw_blob_id
    _delete(session, removed, models.MeshParameters, models.MeshParameters.dataset_id == locked.id)
    _delete(session, removed, models.LtcaDataset, models.LtcaDataset.id == locked.id)
    delete_blobs_if_unreferenced(session, [blob_id], removed)
    session.expunge(locked)
    return removed


def delete_design(session: Session, design: models.Design) -> Removed:
    """Delete ``design`` with its studies (and everything under them) and its LTCA datasets.
    The design row is locked first, so no study can be submitted for it meanwhile. Raises
    :class:`InUse` while one of its studies has live work. Flushes, never commits."""
    removed: Removed = Counter()
    locked = _lock(session, models.Design, design.id)
    if locked is None:
        return removed
    study_ids = list(session.scalars(select(models.Study.id).where(
        models.Study.design_id == locked.id)))
    reason = live_work(session, study_ids)
    if reason is not None:
        raise InUse(f"design {locked.id} is in use: {reason}; cancel the study and wait until "
                    "it has ended before deleting the design")
    _delete_studies(session, study_ids, removed)
    datasets = session.execute(select(models.LtcaDataset.id, models.LtcaDataset.raw_blob_id)
                               .where(models.LtcaDataset.design_id == locked.id)).all()
    dataset_ids = [d.id for d in datasets]
    for batch in _batches(dataset_ids):
        _delete(session, removed, models.MeshParameters,
                models.MeshParameters.dataset_id.in_(batch))
        _delete(session, removed, models.LtcaDataset, models.LtcaDataset.id.in_(batch))
    delete_blobs_if_unreferenced(session, [d.raw_blob_id for d in datasets], removed)
    _delete(session, removed, models.Design, models.Design.id == locked.id)
    session.expunge(locked)
    return removed


# --------------------------------------------------------------------------------------------
# Pruning
# --------------------------------------------------------------------------------------------


def prunable_studies(session: Session, before: datetime) -> list[models.Study]:
    """Cancelled studies that ended (or, never started, were created) before ``before``, with
    no live work left, oldest first."""
    ended = func.coalesce(models.Study.finished, models.Study.created)
    studies = list(session.scalars(select(models.Study).where(
        models.Study.state == StudyState.cancelled, ended < before).order_by(ended)))
    return [s for s in studies if live_work(session, [s.id]) is None]


def prune(session: Session, before: datetime, *, keys_before: datetime | None = None,
          dry_run: bool = False) -> tuple[list[models.Study], Removed]:
    """Delete the data of the cancelled studies that ended before ``before``, every orphaned
    array blob and, with ``keys_before``, the Idempotency-Key records made before it (a
    retry with such a key is then a new request); the studies and the rows removed per
    table. ``dry_run``: delete, count, then roll back, so the counts are exact and nothing
    changes. Flushes, never commits."""
    studies = prunable_studies(session, before)
    removed: Removed = Counter()
    for study in studies:
        removed += delete_study(session, study)
    orphans = orphaned_blobs(session)
    delete_blobs_if_unreferenced(session, orphans, removed)
    if keys_before is not None:
        _delete(session, removed, models.IdempotencyRecord,
                models.IdempotencyRecord.created < keys_before)
    if dry_run:
        session.rollback()
    return studies, removed
