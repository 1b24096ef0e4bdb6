"""The reaper: the database reconciles with the broker, so no accepted job waits forever.

A pass (:func:`reap_stale_jobs`) looks at every live job, run or durability analysis:

1. **A leased job whose holder is lost** (:func:`worker.heartbeat.holder_lost`: a process of
   this host that is gone, or a heartbeat older than ``heartbeat_timeout_s``) gets a new
   attempt from its checkpoint with a new message (attempts + 1), or ends
   ``failed_resource`` past ``max_attempts`` (:mod:`service.lifecycle`); a run of a cancelled
   study ends ``cancelled`` instead. For one heartbeat
   timeout after a database outage the heartbeat rule waits (the holders could not beat
   while the database was away; an outage is nobody's fault); a dead process is judged at
   once.
2. **A run of a cancelled study that no worker holds** ends ``cancelled`` (whatever the
   broker still holds for it), and its study settles.
3. **A job no worker holds whose message was lost** — its current message (next chunk, its
   generation) is neither waiting in the outbox, nor held by the transport (queued,
   reserved or running, :meth:`service.outbox.Transport.in_flight`), nor dispatched less
   than ``lost_message_grace_s`` ago — is sent again: generation + 1 (older copies become
   stale), attempts unchanged (:func:`service.lifecycle.redispatch`). The transport is asked
   twice, a moment apart, so a message in the hand-over between queue and worker is never
   taken for lost. A transport that cannot tell (None) is never second-guessed.
4. Outbox rows nobody sent are sent (:func:`service.outbox.dispatch_pending`), and rows
   dispatched more than ``outbox_retention_s`` ago are deleted.

It runs every ``reaper_interval_s``: in a thread of the embedded pool, and in distributed mode
in the main process of every Celery worker, on the worker's timer
(``worker.celery_app.ReaperStep``). Any number of reapers may run at once: each transition
re-checks its rows under their locks. :func:`release_leases` is the other way a lease ends
without a commit: a Celery worker whose broker connection dropped lets go of the jobs it was
computing at once (``worker.celery_app.ReleasingConsumer``).
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from service.db import models
from service.db.models import aware, utcnow
from service.db.session import session_factory, write_session
from service.lifecycle import (
    LIVE_ANALYSIS_STATES,
    LIVE_RUN_STATES,
    RUNNING,
    AnalysisState,
    RunState,
    end_run,
    lock_analysis,
    lock_run_and_study,
    redispatch,
    requeue_analysis,
    requeue_run,
)
from service.outbox import (
    DURABILITY_TASK,
    RUN_CHUNK_TASK,
    chunk_task_id,
    current_transport,
    dispatch_pending,
    durability_task_id,
    enqueue_chunk,
    enqueue_durability,
    prune_dispatched,
    unacknowledged,
)
from service.reuse import is_waiting, waiting_flag
from service.settings import Settings
from worker.heartbeat import dead_here, holder_lost

log = logging.getLogger(__name__)

#: Seconds between the two questions to the transport before a message is taken for lost.
SECOND_LOOK_S = 0.25
#: Tables of leased jobs.
JobTable = type[models.Run] | type[models.DurabilityAnalysis]


@dataclass
class ReapOutcome:
    """What one pass did, job ids per action."""

    requeued: list[uuid.UUID] = field(default_factory=list)
    cancelled: list[uuid.UUID] = field(default_factory=list)
    resent: list[uuid.UUID] = field(default_factory=list)
    sent: int = 0
    pruned: int = 0

    @property
    def reaped(self) -> int:
        return len(self.requeued) + len(self.cancelled) + len(self.resent)


class _OutageClock:
    """When this process last saw each database come back after an outage (a failed pass),
    by database URL."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._down: set[str] = set()
        self._back_at: dict[str, float] = {}

    def failed(self, database: str) -> None:
        with self._lock:
            self._down.add(database)

    def succeeded(self, database: str) -> None:
        with self._lock:
            if database in self._down:
                self._down.discard(database)
                self._back_at[database] = time.monotonic()

    def in_grace(self, database: str, seconds: float) -> bool:
        with self._lock:
            back = self._back_at.get(database)
            return back is not None and time.monotonic() - back < seconds


_outage = _OutageClock()


# --------------------------------------------------------------------------------------------
# 1. Lost holders
# --------------------------------------------------------------------------------------------


def _leased(settings: Settings, table: JobTable) -> list[tuple[uuid.UUID, str, Any]]:
    with session_factory(settings)() as session:
        rows = session.execute(select(table.id, table.worker, table.heartbeat_at).where(
            table.state == RUNNING, table.lease.is_not(None)))
        return [(job_id, worker, beat) for job_id, worker, beat in rows]


def _lost(settings: Settings, job: models.LeasedJob | None, now: datetime, grace: bool) -> bool:
    """Whether ``job`` (its row locked) is leased by a holder that is lost; during the grace
    after an outage only a dead process counts."""
    if job is None or job.state != RUNNING or job.lease is None:
        return False
    return dead_here(job.worker) if grace else holder_lost(job, settings, now)


def _reason(settings: Settings, job: models.LeasedJob) -> str:
    if dead_here(job.worker):
        return f"worker {job.worker} is gone"
    return f"worker {job.worker} silent for more than {settings.heartbeat_timeout_s:g} s"


def _requeue_run(session: Session, settings: Settings, run_id: uuid.UUID, now: datetime,
                 grace: bool) -> bool:
    locked = lock_run_and_study(session, run_id)
    if locked is None or not _lost(settings, locked[1], now, grace):
        return False
    study, run = locked
    if study.cancel_requested:  # nobody computes it any more: it ends now
        end_run(session, study, run, RunState.cancelled)
        log.warning("run %s: %s; cancelled", run_id, _reason(settings, run))
        return True
    reason = f"{_reason(settings, run)} in chunk {run.chunks_done}"
    if requeue_run(session, study, run, reason, settings.max_attempts):
        enqueue_chunk(session, run, run.chunks_done)
        log.warning("run %s: %s; requeued, attempt %d", run_id, reason, run.attempts)
    else:
        log.warning("run %s: %s; failed_resource", run_id, reason)
    return True


def _requeue_analysis(session: Session, settings: Settings, analysis_id: uuid.UUID,
                      now: datetime, grace: bool) -> bool:
    analysis = lock_analysis(session, analysis_id)
    if analysis is None or not _lost(settings, analysis, now, grace):
        return False
    reason = _reason(settings, analysis)
    if requeue_analysis(analysis, reason, settings.max_attempts):
        enqueue_durability(session, analysis)
        log.warning("durability %s: %s; requeued, attempt %d", analysis_id, reason,
                    analysis.attempts)
    else:
        log.warning("durability %s: %s; failed_resource", analysis_id, reason)
    return True


def _requeue_lost_holders(settings: Settings, outcome: ReapOutcome) -> None:
    now = utcnow()
    grace = _outage.in_grace(settings.database, settings.heartbeat_timeout_s)
    cutoff = now - timedelta(seconds=settings.heartbeat_timeout_s)

    def suspect(worker: str, beat: datetime | None) -> bool:
        stale = beat is None or aware(beat) < cutoff  # type: ignore[operator]
        return dead_here(worker) or (stale and not grace)

    for job_id, worker, beat in _leased(settings, models.Run):
        if suspect(worker, beat):
            with write_session(settings) as session:
                if _requeue_run(session, settings, job_id, now, grace):
                    outcome.requeued.append(job_id)
    for job_id, worker, beat in _leased(settings, models.DurabilityAnalysis):
        if suspect(worker, beat):
            with write_session(settings) as session:
                if _requeue_analysis(session, settings, job_id, now, grace):
                    outcome.requeued.append(job_id)


# --------------------------------------------------------------------------------------------
# 2. Cancelled studies
# --------------------------------------------------------------------------------------------


def _cancel_unheld_runs(settings: Settings, outcome: ReapOutcome) -> None:
    with session_factory(settings)() as session:
        run_ids = list(session.scalars(select(models.Run.id).join(models.Study).where(
            models.Study.cancel_requested.is_(True), models.Run.state.in_(LIVE_RUN_STATES),
            models.Run.lease.is_(None))))
    for run_id in run_ids:
        with write_session(settings) as session:
            locked = lock_run_and_study(session, run_id)
            if locked is None:
                continue
            study, run = locked
            if run.state in LIVE_RUN_STATES and run.lease is None and study.cancel_requested:
                end_run(session, study, run, RunState.cancelled)
                outcome.cancelled.append(run_id)


# --------------------------------------------------------------------------------------------
# 3. Lost messages
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Waiting:
    """A live job no worker holds, and the message it waits for."""

    table: JobTable
    job_id: uuid.UUID
    generation: int
    chunk: int
    task_id: str


def _waiting_jobs(session: Session, now: datetime, grace_s: float) -> list[_Waiting]:
    """Live jobs no worker holds whose current message is not in the outbox unsent and was
    not dispatched (nor the job touched) within ``grace_s``."""
    pending = unacknowledged(session)
    cutoff = now - timedelta(seconds=grace_s)
    found: list[_Waiting] = []

    def quiet(task_id: str, *times: datetime | None) -> bool:
        if task_id in pending and pending[task_id] is None:  # unsent: dispatch sends it
            return False
        latest = [aware(t) for t in (*times, pending.get(task_id)) if t is not None]
        return all(t < cutoff for t in latest if t is not None)

    runs = session.execute(select(
        models.Run.id, models.Run.chunks_done, models.Run.generation, models.Run.heartbeat_at,
        models.Run.created, models.Run.checkpoint).where(models.Run.state.in_(LIVE_RUN_STATES),
                                                         models.Run.lease.is_(None)))
    for run_id, chunk, generation, beat, created, checkpoint in runs:
        if waiting_flag(checkpoint):  # a waiting twin has no message (service.reuse)
            continue
        task_id = chunk_task_id(run_id, chunk, generation)
        if quiet(task_id, beat, created):
            found.append(_Waiting(models.Run, run_id, generation, chunk, task_id))
    table = models.DurabilityAnalysis
    analyses = session.execute(select(
        table.id, table.generation, table.heartbeat_at, table.created).where(
        table.state.in_(LIVE_ANALYSIS_STATES), table.lease.is_(None)))
    for analysis_id, generation, beat, created in analyses:
        task_id = durability_task_id(analysis_id, generation)
        if quiet(task_id, beat, created):
            found.append(_Waiting(table, analysis_id, generation, 0, task_id))
    return found


def _resend(session: Session, job: _Waiting) -> bool:
    """Send ``job`` again (its row locked and re-checked): generation + 1, a new message."""
    reason = "its message was lost by the broker; sent again"
    if job.table is models.Run:
        locked = lock_run_and_study(session, job.job_id)
        if locked is None:
            return False
        run = locked[1]
        if (run.state not in LIVE_RUN_STATES or run.lease is not None or is_waiting(run)
                or (run.generation, run.chunks_done) != (job.generation, job.chunk)):
            return False
        redispatch(run, reason)
        enqueue_chunk(session, run, run.chunks_done)
        return True
    analysis = lock_analysis(session, job.job_id)
    if (analysis is None or analysis.state not in LIVE_ANALYSIS_STATES
            or analysis.lease is not None or analysis.generation != job.generation):
        return False
    redispatch(analysis, reason)
    analysis.state = AnalysisState.queued
    enqueue_durability(session, analysis)
    return True


def _resend_lost_messages(settings: Settings, outcome: ReapOutcome) -> None:
    transport = current_transport()
    if transport is None:
        return
    with session_factory(settings)() as session:
        waiting = _waiting_jobs(session, utcnow(), settings.lost_message_grace_s)
    if not waiting or (first := transport.in_flight()) is None:
        return
    time.sleep(SECOND_LOOK_S)
    if (second := transport.in_flight()) is None:
        return
    for job in waiting:
        if job.task_id in first or job.task_id in second:
            continue
        with write_session(settings) as session:
            if _resend(session, job):
                outcome.resent.append(job.job_id)
                log.warning("%s %s: message %s lost by the broker; sent again",
                            job.table.__tablename__, job.job_id, job.task_id)


# --------------------------------------------------------------------------------------------
# Passes
# --------------------------------------------------------------------------------------------


def reap_stale_jobs(settings: Settings) -> ReapOutcome:
    """One reconciliation pass (the module docstring's steps 1–4); what it did."""
    outcome = ReapOutcome()
    with session_factory(settings)() as session:  # is the database there? (grace, step 1)
        session.execute(select(1))
    _outage.succeeded(settings.database)
    _requeue_lost_holders(settings, outcome)
    _cancel_unheld_runs(settings, outcome)
    _resend_lost_messages(settings, outcome)
    outcome.sent = dispatch_pending(settings)
    with write_session(settings) as session:
        outcome.pruned = prune_dispatched(
            session, utcnow() - timedelta(seconds=settings.outbox_retention_s))
    return outcome


def reap(settings: Settings) -> None:
    """One reaper pass; its errors are logged, never raised (the next pass tries again)."""
    try:
        reap_stale_jobs(settings)
    except OperationalError as exc:
        _outage.failed(settings.database)
        log.warning("reaper: database unavailable (%s); the next pass tries again",
                    type(exc.orig).__name__ if exc.orig is not None else exc)
    except Exception:
        log.warning("reaper: pass failed", exc_info=True)


def reaper_loop(settings: Settings, stop: threading.Event) -> None:
    """Reap every ``reaper_interval_s`` until ``stop`` is set."""
    while not stop.wait(settings.reaper_interval_s):
        reap(settings)


# --------------------------------------------------------------------------------------------
# Letting go of leases
# --------------------------------------------------------------------------------------------


def release_leases(settings: Settings, held: list[tuple[str, dict[str, Any], str]],
                   reason: str) -> int:
    """Let go of the jobs this worker's processes were computing: ``held`` lists (task name,
    keyword arguments, worker-id prefix ``host:pid/``) of each. A job whose lease such a
    process still holds gets a new message at once (generation + 1, attempts unchanged; the
    computation's own commit then finds its lease gone). The number released."""
    released = 0
    for task, kwargs, prefix in held:
        with write_session(settings) as session:
            if task == RUN_CHUNK_TASK and "run_id" in kwargs:
                locked = lock_run_and_study(session, uuid.UUID(str(kwargs["run_id"])))
                run = locked[1] if locked is not None else None
                if run is not None and run.lease is not None and run.worker.startswith(prefix):
                    redispatch(run, reason)
                    enqueue_chunk(session, run, run.chunks_done)
                    released += 1
            elif task == DURABILITY_TASK and "analysis_id" in kwargs:
                analysis = lock_analysis(session, uuid.UUID(str(kwargs["analysis_id"])))
                if (analysis is not None and analysis.lease is not None
                        and analysis.worker.startswith(prefix)):
                    redispatch(analysis, reason)
                    analysis.state = AnalysisState.queued
                    enqueue_durability(session, analysis)
                    released += 1
    if released:
        log.warning("released %d leases: %s", released, reason)
    return released
