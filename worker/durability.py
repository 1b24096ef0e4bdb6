"""The durability job: one analysis of stored per-tooth force histories, shared by the Celery
task ``hypodyn.durability`` (queue ``mesh``) and the embedded pool.

Like a run chunk (:mod:`worker.jobs`), in three phases around a compute phase that holds no
database lock:

1. **Claim** (the analysis row locked): acknowledge the message's outbox row, then skip an
   analysis that has ended, or a stale message (its attempt is below the analysis'
   generation). A message whose lease is still held is judged as a chunk's is
   (:func:`worker.heartbeat.verdict_on_held_lease`): a retry after a database outage takes it
   over, a duplicate of a live holder's message is skipped, and a lost holder starts a new
   attempt, or ends the analysis ``failed_resource`` once ``max_attempts`` attempts have
   started. The claim takes a fresh lease (:func:`service.lifecycle.take_lease`).
2. **Read** the inputs in a read-only session (finished runs do not change) and **compute**
   (:func:`worker.durability_compute.compute_durability`), a heartbeat thread keeping
   ``heartbeat_at`` fresh for the reaper.
3. **Commit** the damage rows, the K_v rows, the summary and the provenance and succeed the
   analysis in one transaction, only while the lease is still ours (rows an earlier attempt
   left are replaced), with the least safety factors and the largest damage in the
   ``run_kpis`` rows of the runs it covers (:func:`service.kpis.store_durability_kpis`).
   A killed worker costs one attempt and never leaves half a result.
"""

from __future__ import annotations

import logging
import uuid
from dataclasses import dataclass

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from service.db import models
from service.db.arrays import load_array
from service.db.models import utcnow
from service.db.session import session_factory, write_session
from service.durability.request import DurabilityRequest
from service.durability.targets import analysis_target, point_refs, target_provenance
from service.kpis import store_durability_kpis
from service.lifecycle import (
    TERMINAL_ANALYSIS_STATES,
    AnalysisState,
    end_job,
    holds_lease,
    lock_analysis,
    requeue_analysis,
    take_lease,
)
from service.outbox import DURABILITY_TASK, TASKS, acknowledge
from service.settings import Settings
from worker.durability_compute import DurabilityInputs, DurabilityOutcome, compute_durability
from worker.heartbeat import Heartbeat, verdict_on_held_lease, worker_id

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


def _claim(session: Session, settings: Settings, analysis_id: uuid.UUID, attempt: int | None,
           retry: bool = False) -> tuple[str, AnalysisClaim | None]:
    if attempt is not None:
        acknowledge(session, TASKS[DURABILITY_TASK].task_id(
            {"analysis_id": analysis_id, "attempt": attempt}))
    analysis = lock_analysis(session, analysis_id)
    if analysis is None:
        return "skipped: no such analysis", None
    if analysis.state in TERMINAL_ANALYSIS_STATES:
        return f"skipped: analysis is {analysis.state}", None
    if attempt is not None and attempt < analysis.generation:
        return f"skipped: stale message (attempt {attempt} < {analysis.generation})", None
    verdict = (verdict_on_held_lease(analysis, settings, retry)
               if analysis.lease is not None else "take_over")
    if verdict == "live_holder":
        return f"skipped: analysis is being computed by {analysis.worker}", None
    if verdict == "lost_holder":
        reason = f"delivered again after its worker {analysis.worker} was lost"
        if not requeue_analysis(analysis, reason, settings.max_attempts):
            log.warning("durability %s: %s; failed_resource", analysis_id, reason)
            return AnalysisState.failed_resource, None
        log.warning("durability %s: %s; attempt %d", analysis_id, reason, analysis.attempts)
    token = take_lease(analysis, worker_id())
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
    if analysis is None or not holds_lease(analysis, claim.token):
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
    store_durability_kpis(session, analysis, outcome.damage)  # the runs' safety factors
    end_job(analysis, AnalysisState.succeeded)
    return AnalysisState.succeeded


def _fail(session: Session, claim: AnalysisClaim, state: AnalysisState, error: str) -> None:
    analysis = _holding(session, claim)
    if analysis is not None:
        end_job(analysis, state, error)


def execute_durability(settings: Settings, analysis_id: str | uuid.UUID,
                       attempt: int | None = None, *, retry: bool = False) -> str:
    """Compute durability analysis ``analysis_id`` (idempotent; see the module docstring).

    ``attempt`` is the generation the message was sent for (the task id's last part); None
    skips the staleness check; ``retry``: the message is retried after a database outage.
    Returns ``"succeeded"``, ``"failed"``, ``"failed_resource"``
    or ``"skipped: …"``. Input and solver errors end the analysis ``failed`` with the message,
    a MemoryError ``failed_resource``; database errors propagate (the caller retries them,
    :mod:`worker.jobs`).
    """
    aid = uuid.UUID(str(analysis_id))
    with write_session(settings) as session:
        outcome, claim = _claim(session, settings, aid, attempt, retry)
        session.commit()
        if claim is None:
            return outcome
        try:
            with Heartbeat(settings, models.DurabilityAnalysis, aid, claim.token):
                result = compute_durability(load_inputs(settings, claim))
        except OperationalError:  # reading the inputs met a database outage: not the job's
            raise                 # fault, the executor retries the message (worker.jobs)
        except MemoryError:
            _fail(session, claim, AnalysisState.failed_resource, "out of memory")
            return AnalysisState.failed_resource
        except Exception as exc:  # input and solver errors, the soft time limit
            log.info("durability %s failed: %s", aid, exc, exc_info=True)
            _fail(session, claim, AnalysisState.failed, f"{type(exc).__name__}: {exc}")
            return AnalysisState.failed
        return _commit(session, claim, result)


def fail_analysis(settings: Settings, analysis_id: str | uuid.UUID, exc: BaseException) -> None:
    """Best effort: an unexpected error of the job ends a live analysis ``failed``."""
    try:
        with write_session(settings) as session:
            analysis = lock_analysis(session, uuid.UUID(str(analysis_id)))
            if analysis is not None and analysis.state not in TERMINAL_ANALYSIS_STATES:
                end_job(analysis, AnalysisState.failed, f"{type(exc).__name__}: {exc}")
    except Exception:
        log.warning("durability %s: could not record %r", analysis_id, exc, exc_info=True)
