"""The run-chunk job: one chunk of one run, in three short transactions around a compute phase
that holds no database lock.

1. **Claim** (study row locked, then the run row): acknowledge the message's outbox row, then
   skip a chunk that is already done, a stale message (its generation is below the run's), a
   run that is terminal, or a cancelled study. A chunk whose lease is still held is judged by
   :func:`worker.heartbeat.verdict_on_held_lease`: the retry of this message after a database
   outage takes it over (no attempt counted); a copy whose holder is alive is a duplicate and
   skipped; a holder that is gone (the broker redelivered the message after its worker died)
   starts a new attempt, or ends the run ``failed_resource`` once ``max_attempts`` attempts
   have started. The claim takes a fresh lease (:func:`service.lifecycle.take_lease`).
2. **Compute** the chunk's points (:func:`worker.compute.compute_chunk`), a heartbeat thread
   keeping ``heartbeat_at`` fresh.
3. **Commit** the chunk's RunPoint rows, tooth histories and the new checkpoint (continuation
   state as a list) with ``chunks_done``/``points_done`` in one transaction, only while the
   lease is still ours; rows that exist already are skipped. The last chunk stores the run's
   figures of merit (``run_kpis``, :func:`service.kpis.store_run_kpis`) and succeeds the run
   (and settles the study); otherwise the next chunk goes to the outbox, sent after the
   commit. A killed worker costs at most the chunk it held and never duplicates a row.
"""

from __future__ import annotations

import logging
import math
import uuid
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service import repository
from service.db import models
from service.db.arrays import store_array
from service.db.models import utcnow
from service.db.session import write_session
from service.jsonsafe import json_safe
from service.kpis import store_run_kpis
from service.lifecycle import (
    TERMINAL_RUN_STATES,
    RunState,
    end_run,
    holds_lease,
    lock_run_and_study,
    requeue_run,
    settle_study,
    take_lease,
)
from service.outbox import RUN_CHUNK_TASK, TASKS, acknowledge, dispatch_pending, enqueue_chunk
from service.reuse import is_waiting
from service.settings import Settings
from service.studies import chunk_plan
from service.study_spec import StudySpec
from worker.compute import TOOTH_HISTORY_UNITS, ChunkInput, ChunkResult, PointRow, compute_chunk
from worker.heartbeat import Heartbeat, verdict_on_held_lease, worker_id

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Claim:
    """A claimed chunk: which one, the lease that holds it, and the compute phase's input."""

    chunk: int
    n_chunks: int
    token: str
    job: ChunkInput


def _ltca_text(session: Session, dataset_id: uuid.UUID | None) -> str:
    dataset = session.get(models.LtcaDataset, dataset_id)
    if dataset is None:
        raise LookupError(f"LTCA dataset {dataset_id} no longer exists")
    return repository.ltca_text(session=session, dataset=dataset)


def _claim(session: Session, settings: Settings, run_id: uuid.UUID, chunk: int,
           attempt: int | None, retry: bool = False) -> tuple[str, Claim | None]:
    if attempt is not None:
        acknowledge(session, TASKS[RUN_CHUNK_TASK].task_id(
            {"run_id": run_id, "chunk": chunk, "attempt": attempt}))
    locked = lock_run_and_study(session, run_id)
    if locked is None:
        return "skipped: no such run", None
    study, run = locked
    if run.state in TERMINAL_RUN_STATES:
        return f"skipped: run is {run.state}", None
    if chunk < run.chunks_done:
        return f"skipped: chunk {chunk} is done", None
    if chunk > run.chunks_done:
        return f"skipped: chunk {chunk} is ahead of the checkpoint ({run.chunks_done})", None
    if attempt is not None and attempt < run.generation:
        return f"skipped: stale message (attempt {attempt} < {run.generation})", None
    if is_waiting(run):
        return f"skipped: run waits for the results of run {run.reused_from}", None
    if study.cancel_requested:
        end_run(session, study, run, RunState.cancelled)
        return "cancelled", None
    if run.lease is not None:
        verdict = verdict_on_held_lease(run, settings, retry)
        if verdict == "live_holder":
            return f"skipped: chunk {chunk} is being computed by {run.worker}", None
        if verdict == "lost_holder":
            reason = f"chunk {chunk} delivered again after its worker {run.worker} was lost"
            if not requeue_run(session, study, run, reason, settings.max_attempts):
                log.warning("run %s: %s; failed_resource", run_id, reason)
                return "failed_resource", None
            log.warning("run %s: %s; attempt %d", run_id, reason, run.attempts)
    token = take_lease(run, worker_id())
    settle_study(session, study)
    spec = StudySpec.model_validate(study.spec)
    cp = dict(run.checkpoint or {})
    plan = chunk_plan(spec.analysis, int(cp["chunk_points"]))
    part = plan[chunk]
    design = session.get_one(models.Design, study.design_id)
    # read every time (one blob): the cached system may be evicted before the compute phase
    text = _ltca_text(session, spec.mesh.ltca_dataset_id) if spec.mesh.kind == "ltca" else None
    y0 = cp.get("states", {}).get(part.direction) if part.direction in ("up", "down") else None
    job = ChunkInput(run_id=run.id, study_id=study.id, spec=spec, design_body=dict(design.body),
                     parameters=dict(run.parameters), part=part, y0=y0, ltca_text=text)
    return "claimed", Claim(chunk=chunk, n_chunks=len(plan), token=token, job=job)


def _holding(session: Session, claim: Claim) -> tuple[models.Study, models.Run] | None:
    """Study and run locked, if ``claim`` still holds the run's lease."""
    locked = lock_run_and_study(session, claim.job.run_id)
    if locked is None or not holds_lease(locked[1], claim.token):
        log.warning("run %s chunk %d: lease lost (now %s), results discarded", claim.job.run_id,
                    claim.chunk, locked[1].worker if locked else None)
        return None
    return locked


def _store_points(session: Session, run_id: uuid.UUID, rows: list[PointRow]) -> None:
    if not rows:
        return
    existing = set(session.execute(select(models.RunPoint.direction, models.RunPoint.point_index)
                                   .where(models.RunPoint.run_id == run_id)).all())
    for row in rows:
        if (row.direction, row.index) in existing:
            continue
        session.add(models.RunPoint(run_id=run_id, direction=row.direction,
                                    point_index=row.index, mesh_frequency_hz=row.frequency,
                                    extra=json_safe(row.extra), **json_safe(row.columns)))
        for pair, data in row.histories:
            blob = store_array(session, data, units=TOOTH_HISTORY_UNITS)
            session.add(models.ToothHistory(run_id=run_id, direction=row.direction,
                                            point_index=row.index, pair=pair,
                                            mesh_frequency_hz=row.frequency, blob_id=blob.id))
    session.flush()


def _run_summary(session: Session, run: models.Run, chunk: ChunkResult) -> dict[str, Any] | None:
    """The run-level summary: modes and LTI as computed; NLTV aggregated over its points."""
    if run.points_total == 0 or (chunk.points and chunk.points[0].direction == "lti"):
        return chunk.summary
    points = session.execute(select(models.RunPoint.status, models.RunPoint.regime,
                                    models.RunPoint.dte_rms, models.RunPoint.dynamic_factor)
                             .where(models.RunPoint.run_id == run.id)).all()
    n_histories = session.scalar(select(func.count()).select_from(models.ToothHistory).where(
        models.ToothHistory.run_id == run.id))

    def count(values: list[str]) -> dict[str, int]:
        return {v: values.count(v) for v in sorted(set(values))}

    def finite(values: list[float | None]) -> list[float]:
        return [v for v in values if v is not None and math.isfinite(v)]

    summary: dict[str, Any] = json_safe({
        **(chunk.summary or {}), "points": len(points),
        "statuses": count([p.status for p in points]),
        "regimes": count([p.regime for p in points]),
        "max_dte_rms_m": max(finite([p.dte_rms for p in points]), default=None),
        "max_dynamic_factor": max(finite([p.dynamic_factor for p in points]), default=None),
        "tooth_histories": int(n_histories or 0)})
    return summary


def _commit_chunk(session: Session, claim: Claim, result: ChunkResult) -> str:
    """Write the chunk if the lease is still ours: ``"done"`` (next chunk queued),
    ``"succeeded"``, ``"cancelled"`` or ``"skipped: lease lost"``."""
    held = _holding(session, claim)
    if held is None:
        return "skipped: lease lost"
    study, run = held
    _store_points(session, run.id, result.points)
    cp = dict(run.checkpoint or {})
    if result.final_state is not None:
        cp["states"] = {**cp.get("states", {}), claim.job.part.direction: result.final_state}
    run.checkpoint = cp
    run.lease = None
    run.chunks_done = claim.chunk + 1
    run.points_done = min(run.points_total, run.points_done + len(claim.job.part.points))
    run.heartbeat_at = utcnow()
    if run.chunks_done >= claim.n_chunks:
        session.flush()
        run.summary = _run_summary(session, run, result)
        store_run_kpis(session, run, study)  # the figures of merit, with the last points
        end_run(session, study, run, RunState.succeeded)
        return "succeeded"
    if study.cancel_requested:
        end_run(session, study, run, RunState.cancelled)
        return "cancelled"
    enqueue_chunk(session, run, run.chunks_done)
    return "done"


def _end_live_run(session: Session, run_id: uuid.UUID, error: str, token: str | None,
                  state: RunState) -> None:
    """End a live run as ``state`` (only while ``token`` holds its lease, if given)."""
    locked = lock_run_and_study(session, run_id)
    if locked is None or locked[1].state in TERMINAL_RUN_STATES:
        return
    study, run = locked
    if token is not None and run.lease != token:
        return
    end_run(session, study, run, state, error)


def fail_run(settings: Settings, run_id: str | uuid.UUID, exc: BaseException) -> None:
    """Best effort: an unexpected error of a chunk job ends its live run ``failed``."""
    try:
        with write_session(settings) as session:
            _end_live_run(session, uuid.UUID(str(run_id)), f"{type(exc).__name__}: {exc}",
                          None, RunState.failed)
    except Exception:
        log.warning("run %s: could not record %r", run_id, exc, exc_info=True)


def execute_chunk(settings: Settings, run_id: str | uuid.UUID, chunk: int,
                  attempt: int | None = None, *, retry: bool = False) -> str:
    """Compute chunk ``chunk`` of run ``run_id`` (idempotent; see the module docstring).

    ``attempt`` is the generation the message was sent for (the task id's last part); None
    skips the staleness check. ``retry``: this message is being retried after a database
    outage (its earlier execution may hold the lease). Returns what happened: ``"done"``,
    ``"succeeded"``, ``"failed"``, ``"cancelled"``, ``"failed_resource"`` or ``"skipped: …"``.
    Errors of the computation (bad input, non-convergence, the soft time limit) end the run
    ``failed`` with the message, a MemoryError ``failed_resource``; database errors propagate
    (the caller retries them, :mod:`worker.jobs`).
    """
    run_uuid = uuid.UUID(str(run_id))
    with write_session(settings) as session:  # the task's one session, short transactions
        outcome, claim = _claim(session, settings, run_uuid, chunk, attempt, retry)
        session.commit()
        if claim is None:
            return outcome
        try:
            with Heartbeat(settings, models.Run, run_uuid, claim.token):
                result = compute_chunk(claim.job, settings.nltv_workers)  # no database access
        except MemoryError:
            _end_live_run(session, run_uuid, f"chunk {chunk}: out of memory", claim.token,
                          RunState.failed_resource)
            return RunState.failed_resource
        except Exception as exc:  # the solver's errors, the soft time limit
            log.info("run %s chunk %d failed: %s", run_uuid, chunk, exc, exc_info=True)
            _end_live_run(session, run_uuid, f"chunk {chunk}: {type(exc).__name__}: {exc}",
                          claim.token, RunState.failed)
            return RunState.failed
        outcome = _commit_chunk(session, claim, result)
    if outcome == "done":
        dispatch_pending(settings)
    return outcome
