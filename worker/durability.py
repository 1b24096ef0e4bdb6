"""The durability job: one analysis of stored per-tooth force histories, shared by the Celery
task ``hypodyn.durability`` (queue ``mesh``) and the embedded pool.

Like a run chunk (:mod:`worker.jobs`), in three phases around a compute phase that holds no
database lock:

1. **Claim** (the analysis row locked): skip an analysis that has ended, or a stale message
   (its attempt is below the analysis' generation). A message delivered again while the lease
   is still held (its worker was lost: late ack, rejected on worker loss) starts a new
   attempt, or fails the analysis once ``max_attempts`` attempts have started. The claim
   writes a fresh lease.
2. **Read** the inputs in a read-only session (finished runs do not change) and **compute**
   (:func:`service.durability.compute_durability`), a heartbeat thread keeping
   ``heartbeat_at`` fresh for the reaper.
3. **Commit** the damage rows, the K_v rows, the summary and the provenance and succeed the
   analysis in one transaction, only while the lease is still ours (rows an earlier attempt
   left are replaced). A killed worker costs one attempt and never leaves half a result.
"""

from __future__ import annotations

import logging
import uuid
from dataclasses import dataclass

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from service.db import models
from service.db.arrays import load_array
from service.db.session import session_factory, write_session
from service.durability import (
    DurabilityInputs,
    DurabilityOutcome,
    DurabilityRequest,
    analysis_target,
    compute_durability,
    end_analysis,
    lock_analysis,
    point_refs,
    requeue_analysis,
    target_provenance,
)
from service.settings import Settings
from service.studies import utcnow
from worker.jobs import Heartbeat, worker_id

log = logging.getLogger(__name__)

#: Tooth histories read per query.
READ_BATCH = 500


@dataclass(frozen=True, eq=False)
class AnalysisClaim:
    """What the compute phase needs of a claimed analysis (plain data)."""

    analysis_id: uuid.UUID
    token: str
    scope: str
    study_id: uuid.UUID
    run_id: uuid.UUID | None
    request: DurabilityRequest


def _claim(session: Session, settings: Settings, analysis_id: uuid.UUID, attempt: int | None
           ) -> tuple[str, AnalysisClaim | None]:
    analysis = lock_analysis(session, analysis_id)
    if analysis is None:
        return "skipped: no such analysis", None
    if analysis.state in models.TERMINAL_DURABILITY_STATES:
        return f"skipped: analysis is {analysis.state}", None
    if attempt is not None and attempt < analysis.generation:
        return f"skipped: stale message (attempt {attempt} < {analysis.generation})", None
    if analysis.lease is not None:
        reason = f"delivered again after its worker {analysis.worker} was lost"
        if not requeue_analysis(analysis, reason, settings.max_attempts):
            log.warning("durability %s: %s; failed", analysis_id, reason)
            return "failed", None
        log.warning("durability %s: %s; attempt %d", analysis_id, reason, analysis.attempts)
    elif analysis.attempts == 0:
        analysis.attempts = 1
    now = utcnow()
    token = uuid.uuid4().hex
    analysis.lease, analysis.state, analysis.worker = token, "running", worker_id()
    analysis.heartbeat_at, analysis.started_at = now, analysis.started_at or now
    return "claimed", AnalysisClaim(analysis.id, token, analysis.scope, analysis.study_id,
                                    analysis.run_id,
                                    DurabilityRequest.model_validate(analysis.spec))


def load_inputs(settings: Settings, claim: AnalysisClaim) -> DurabilityInputs:
    """The analysis' design, simulated points and tooth histories (checksums verified)."""
    with session_factory(settings)() as session:
        study = session.get_one(models.Study, claim.study_id)
        run = session.get_one(models.Run, claim.run_id) if claim.run_id is not None else None
        target = analysis_target(session, study, run)
        refs = point_refs(session, target)
        ids = [h for r in refs for h in r.history_ids]
        histories = {}
        for k in range(0, len(ids), READ_BATCH):
            rows = session.execute(
                select(models.ToothHistory.id, models.ArrayBlob)
                .join(models.ArrayBlob, models.ArrayBlob.id == models.ToothHistory.blob_id)
                .where(models.ToothHistory.id.in_(ids[k:k + READ_BATCH])))
            for hid, blob in rows:
                histories[hid] = np.asarray(load_array(blob), dtype=np.float64).reshape(-1, 4)
        provenance = target_provenance(target, session.get_one(models.Design, study.design_id))
    return DurabilityInputs(claim.request, target.design, tuple(refs), histories, provenance)


def _holding(session: Session, claim: AnalysisClaim) -> models.DurabilityAnalysis | None:
    analysis = lock_analysis(session, claim.analysis_id)
    if analysis is None or analysis.state != "running" or analysis.lease != claim.token:
        log.warning("durability %s: lease lost, results discarded", claim.analysis_id)
        return None
    return analysis


def _commit(session: Session, claim: AnalysisClaim, outcome: DurabilityOutcome) -> str:
    analysis = _holding(session, claim)
    if analysis is None:
        return "skipped: lease lost"
    for table in (models.DurabilityDamage, models.DurabilityKv):
        session.execute(delete(table).where(table.analysis_id == analysis.id))
    now = utcnow()
    for table, rows in ((models.DurabilityDamage, outcome.damage),
                        (models.DurabilityKv, outcome.kv)):
        session.execute(insert(table), [
            {**row, "id": uuid.uuid4(), "created": now, "analysis_id": analysis.id}
            for row in rows])
    analysis.summary, analysis.provenance = outcome.summary, outcome.provenance
    end_analysis(analysis, "succeeded")
    return "succeeded"


def _fail(session: Session, claim: AnalysisClaim, error: str) -> None:
    analysis = _holding(session, claim)
    if analysis is not None:
        end_analysis(analysis, "failed", error)


def execute_durability(settings: Settings, analysis_id: str | uuid.UUID,
                       attempt: int | None = None) -> str:
    """Compute durability analysis ``analysis_id`` (idempotent; see the module docstring).

    ``attempt`` is the generation the message was sent for (the task id's last part); None
    skips the staleness check. Returns ``"succeeded"``, ``"failed"`` or ``"skipped: …"``.
    Input and solver errors end the analysis ``failed`` with the message; database errors
    propagate (the Celery task retries them).
    """
    aid = uuid.UUID(str(analysis_id))
    with write_session(settings) as session:
        outcome, claim = _claim(session, settings, aid, attempt)
        session.commit()
        if claim is None:
            return outcome
        try:
            with Heartbeat(settings, aid, model=models.DurabilityAnalysis):
                result = compute_durability(load_inputs(settings, claim))
        except MemoryError:
            _fail(session, claim, "out of memory")
            return "failed"
        except Exception as exc:  # input and solver errors, the soft time limit
            log.info("durability %s failed: %s", aid, exc, exc_info=True)
            _fail(session, claim, f"{type(exc).__name__}: {exc}")
            return "failed"
        return _commit(session, claim, result)


def fail_unexpected_analysis(settings: Settings, analysis_id: str | uuid.UUID,
                             exc: BaseException) -> None:
    """Best effort: an unexpected error of the job ends a live analysis ``failed``."""
    try:
        with write_session(settings) as session:
            analysis = lock_analysis(session, uuid.UUID(str(analysis_id)))
            if analysis is not None and analysis.state not in (
                    models.TERMINAL_DURABILITY_STATES):
                end_analysis(analysis, "failed", f"{type(exc).__name__}: {exc}")
    except Exception:
        log.warning("durability %s: could not record %r", analysis_id, exc, exc_info=True)
