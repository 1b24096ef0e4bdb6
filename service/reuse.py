"""Run reuse by content key: a run whose inputs equal those of a run already computed in the
same project takes a copy of its results instead of being computed again.

:func:`content_key` is the SHA-256 (hex) of a canonical JSON object of everything a run's
results depend on, and of nothing else:

* ``design`` — :func:`service.repository.design_hash` of the run's design variant (the base
  design with the run's parameters set): two runs that reach the same design by different
  parameter paths share a key, a change of any design field changes it;
* ``mesh`` — the mesh source: ``kind``, ``model`` and ``torque`` as given; for ``ltca`` the
  dataset's ``content_hash`` (not its id: the same file uploaded twice is the same input); for
  ``builtin`` and ``ltca`` the synthesis options (``synthesis_options_hash`` of the defaults
  every run uses) and, for ``builtin``, the built-in LTCA generator's version
  (``solver.ltca.builtin.TOOL_VERSION``);
* ``analysis`` — the study's ``analysis`` block as validated (kind, sweep, record_cycles,
  store_tooth_histories), defaults filled in;
* ``solver`` — the installed hypodyn version (:func:`service.export.hypodyn_version`): a new
  release may compute other numbers, so it invalidates every key.

The study's name, its space (other than through the variant), its chunking and the project are
not in the key; reuse is confined to a project by the lookup (:func:`find_sources`), never by
the key.

A run whose key equals a ``succeeded`` run's is born succeeded (:func:`copy_results`:
points, tooth histories with *copies* of their array blobs, so deleting either study never
touches the other's arrays; summary, counters; its KPI row computed from the copied points),
``reused_from`` naming the source. A run whose key equals a run still being computed is a
*waiting twin*: queued, not dispatched, ``reused_from`` set and
``checkpoint["reuse_pending"]`` true (the reaper, the embedded pool's recovery and
resubmission skip it; cancelling its study ends it). When the original ends
(:func:`on_run_end`, called by :func:`service.lifecycle.end_run` in the same transaction) a
succeeded original's results are copied into its twins; a failed or cancelled one's twins are
released and dispatched to compute themselves.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import asdict
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from service import repository
from service.db import models
from service.db.models import utcnow
from service.kpis import store_run_kpis
from service.study_spec import AnalysisSpec, MeshSpec
from solver.design import Design
from solver.ltca.builtin import TOOL_VERSION as BUILTIN_LTCA_VERSION
from solver.synthesis import SynthesisOptions

#: The checkpoint flag of a waiting twin (not dispatched; the reaper and resubmission skip it).
REUSE_PENDING = "reuse_pending"

#: Run states, as stored (``service.lifecycle.RunState``, which imports this module lazily).
_SUCCEEDED = "succeeded"
_LIVE = ("queued", "running")


def solver_version() -> str:
    """The version that computes runs now (part of every key)."""
    from service.export import hypodyn_version  # pyarrow: only when a key is computed

    return hypodyn_version()


def content_key(*, variant: Design, mesh: MeshSpec, analysis: AnalysisSpec,
                ltca_content_hash: str | None = None, version: str | None = None) -> str:
    """SHA-256 (hex, 64 characters) of what a run's results depend on (module docstring).

    ``variant`` is the run's design (:func:`service.studies.variant_of`); ``ltca_content_hash``
    the LTCA dataset's ``content_hash`` (required when ``mesh.kind == "ltca"``); ``version``
    the solver version (default :func:`solver_version`).
    """
    source: dict[str, Any] = {"kind": mesh.kind, "model": mesh.model, "torque": mesh.torque}
    if mesh.kind == "ltca":
        if ltca_content_hash is None:
            raise ValueError("an ltca mesh source needs the dataset's content hash")
        source["ltca_content_hash"] = ltca_content_hash
    if mesh.kind in ("builtin", "ltca"):
        source["synthesis_options"] = repository.synthesis_options_hash(SynthesisOptions())
    if mesh.kind == "builtin":
        source["builtin_ltca_version"] = BUILTIN_LTCA_VERSION
        source["builtin_ltca_options"] = asdict(SynthesisOptions())
    body = {"design": repository.design_hash(variant), "mesh": source,
            "analysis": analysis.model_dump(mode="json"),
            "solver": solver_version() if version is None else version}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def is_waiting(run: models.Run) -> bool:
    """Whether ``run`` is a waiting twin (waits for another run's results, not dispatched)."""
    return bool((run.checkpoint or {}).get(REUSE_PENDING))


def waiting_flag(checkpoint: dict[str, Any] | None) -> bool:
    """:func:`is_waiting` of a bare checkpoint column value."""
    return bool((checkpoint or {}).get(REUSE_PENDING))


# --------------------------------------------------------------------------------------------
# Sources
# --------------------------------------------------------------------------------------------


def find_sources(session: Session, project_id: uuid.UUID, keys: Iterable[str]
                 ) -> tuple[dict[str, uuid.UUID], dict[str, uuid.UUID]]:
    """Per content key, a ``succeeded`` run of the project to copy, and a run being computed
    (live, not itself waiting) to wait for; oldest first. Succeeded wins."""
    wanted = sorted(set(keys))
    done: dict[str, uuid.UUID] = {}
    live: dict[str, uuid.UUID] = {}
    for start in range(0, len(wanted), 500):
        rows = session.execute(
            select(models.Run.content_key, models.Run.id, models.Run.state,
                   models.Run.checkpoint)
            .join(models.Study, models.Study.id == models.Run.study_id)
            .where(models.Study.project_id == project_id,
                   models.Run.content_key.in_(wanted[start:start + 500]),
                   models.Run.state.in_((_SUCCEEDED, *_LIVE)))
            .order_by(models.Run.created, models.Run.id)).all()
        for key, run_id, state, checkpoint in rows:
            if state == _SUCCEEDED:
                done.setdefault(key, run_id)
            elif not waiting_flag(checkpoint):
                live.setdefault(key, run_id)
    return done, {k: v for k, v in live.items() if k not in done}


# --------------------------------------------------------------------------------------------
# Copying results
# --------------------------------------------------------------------------------------------

#: RunPoint columns that identify the row rather than hold a result.
_IDENTITY = frozenset({"id", "run_id", "study_id", "created"})


def _columns(model: type[models.Base]) -> list[str]:
    return [c.key for c in model.__table__.columns if c.key not in _IDENTITY]


def copy_results(session: Session, source: models.Run, target: models.Run) -> None:
    """Make ``target`` a succeeded copy of the succeeded ``source``: its points, tooth
    histories (each array blob copied to a new blob), KPI row, summary and counters;
    ``reused_from`` = source. ``target``'s own rows, if any, are replaced. Flushes."""
    copy_points(session, source.id, target)
    target.summary = None if source.summary is None else dict(source.summary)
    target.chunks_total, target.chunks_done = source.chunks_total, source.chunks_total
    target.points_total, target.points_done = source.points_total, source.points_done
    checkpoint = {k: v for k, v in (target.checkpoint or {}).items() if k != REUSE_PENDING}
    target.checkpoint = {**checkpoint, "states": dict((source.checkpoint or {}).get("states", {}))}
    target.reused_from = source.id
    now = utcnow()
    target.state, target.error, target.lease = _SUCCEEDED, "", None
    target.started_at, target.finished_at, target.heartbeat_at = now, now, now
    session.flush()


def copy_points(session: Session, source_id: uuid.UUID, target: models.Run) -> None:
    """Copy the stored rows of run ``source_id`` (points, tooth histories and their blobs) to
    ``target`` (which must have none) and store its KPI row
    (:func:`service.kpis.store_run_kpis`)."""
    point_columns = _columns(models.RunPoint)
    for point in session.scalars(select(models.RunPoint).where(
            models.RunPoint.run_id == source_id)):
        session.add(models.RunPoint(run_id=target.id,
                                    **{c: getattr(point, c) for c in point_columns}))
    histories = session.scalars(select(models.ToothHistory).where(
        models.ToothHistory.run_id == source_id)).all()
    blobs = _copy_blobs(session, [h.blob_id for h in histories])
    for history in histories:
        session.add(models.ToothHistory(
            run_id=target.id, direction=history.direction, point_index=history.point_index,
            pair=history.pair, mesh_frequency_hz=history.mesh_frequency_hz,
            blob_id=blobs[history.blob_id]))
    session.flush()
    store_run_kpis(session, target)  # from the copied points; durability of its own analyses


def _copy_blobs(session: Session, blob_ids: Sequence[uuid.UUID]) -> dict[uuid.UUID, uuid.UUID]:
    """New array blobs with the bytes of ``blob_ids`` (still compressed, checksums kept);
    old id → new id."""
    mapping: dict[uuid.UUID, uuid.UUID] = {}
    unique = sorted(set(blob_ids))
    for start in range(0, len(unique), 200):
        for blob in session.scalars(select(models.ArrayBlob).where(
                models.ArrayBlob.id.in_(unique[start:start + 200]))):
            new = models.ArrayBlob(id=uuid.uuid4(), sha256=blob.sha256, dtype=blob.dtype,
                                   shape=list(blob.shape), units=blob.units, codec=blob.codec,
                                   nbytes=blob.nbytes, data=blob.data)
            session.add(new)
            mapping[blob.id] = new.id
    session.flush()
    return mapping


# --------------------------------------------------------------------------------------------
# Waiting twins
# --------------------------------------------------------------------------------------------


def mark_waiting(run: models.Run, source_id: uuid.UUID) -> None:
    """Make ``run`` (queued, not yet dispatched) wait for the live run ``source_id``."""
    run.reused_from = source_id
    run.checkpoint = {**(run.checkpoint or {}), REUSE_PENDING: True}


def release(run: models.Run) -> None:
    """A waiting twin computes itself after all: no source, no flag (the caller dispatches)."""
    run.reused_from = None
    run.checkpoint = {k: v for k, v in (run.checkpoint or {}).items() if k != REUSE_PENDING}


def waiting_twins(session: Session, source_ids: Sequence[uuid.UUID]) -> list[uuid.UUID]:
    """Ids of the live waiting twins of the runs ``source_ids``."""
    if not source_ids:
        return []
    rows = session.execute(select(models.Run.id, models.Run.checkpoint).where(
        models.Run.reused_from.in_(list(source_ids)), models.Run.state.in_(_LIVE))).all()
    return [run_id for run_id, checkpoint in rows if waiting_flag(checkpoint)]


def on_run_end(session: Session, run: models.Run) -> None:
    """``run`` has just ended (its row locked, in the transaction that ended it): copy its
    results into its waiting twins if it succeeded, else release them to be computed. Each
    twin is locked with its study (study first) and its study settled."""
    from service.lifecycle import lock_run_and_study, settle_study  # lifecycle imports us
    from service.outbox import enqueue_chunk

    for twin_id in waiting_twins(session, [run.id]):
        locked = lock_run_and_study(session, twin_id)
        if locked is None:
            continue
        study, twin = locked
        if twin.state not in _LIVE or not is_waiting(twin) or twin.reused_from != run.id:
            continue
        if study.cancel_requested:
            release(twin)
            twin.state, twin.finished_at = "cancelled", utcnow()
        elif run.state == _SUCCEEDED:
            copy_results(session, run, twin)
        else:
            release(twin)
            enqueue_chunk(session, twin, 0)
        session.flush()
        settle_study(session, study)


def release_twins_of(session: Session, source_ids: Sequence[uuid.UUID]) -> None:
    """The runs ``source_ids`` were ended without :func:`service.lifecycle.end_run` (a bulk
    cancel): their waiting twins compute themselves."""
    from service.lifecycle import lock_run_and_study, settle_study
    from service.outbox import enqueue_chunk

    for twin_id in waiting_twins(session, source_ids):
        locked = lock_run_and_study(session, twin_id)
        if locked is None:
            continue
        study, twin = locked
        if twin.state not in _LIVE or not is_waiting(twin):
            continue
        release(twin)
        if study.cancel_requested:
            twin.state, twin.finished_at = "cancelled", utcnow()
        else:
            enqueue_chunk(session, twin, 0)
        session.flush()
        settle_study(session, study)
