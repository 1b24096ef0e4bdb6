"""The reaper: jobs whose worker stopped beating get a new attempt, and unsent work is sent.

A pass (:func:`reap`) looks at every leased job — a running run or durability analysis that
holds a lease — whose heartbeat is older than ``heartbeat_timeout_s``: its worker is taken for
lost, and the job is requeued from its checkpoint with a new message (attempts + 1), or ended
``failed_resource`` past ``max_attempts`` (:mod:`service.lifecycle`). A running run between
chunks holds no lease (its next chunk waits in the queue) and is not stale. The pass then
sends outbox rows nobody sent (:func:`service.outbox.dispatch_pending`).

It runs every ``reaper_interval_s``: in a thread of the embedded pool, and in distributed mode
in the main process of every Celery worker, on the worker's timer
(``worker.celery_app.ReaperStep``). Any number of reapers may run at once: each transition
re-checks its rows under their locks.
"""

from __future__ import annotations

import logging
import threading
import uuid
from datetime import datetime, timedelta

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.db import models
from service.db.session import session_factory, write_session
from service.lifecycle import (
    RUNNING,
    aware,
    lock_analysis,
    lock_run_and_study,
    requeue_analysis,
    requeue_run,
    utcnow,
)
from service.outbox import dispatch_pending, enqueue_chunk, enqueue_durability
from service.settings import Settings

log = logging.getLogger(__name__)


def _silent(job: models.LeasedJob | None, cutoff: datetime) -> bool:
    """Whether ``job`` (its row locked) is leased and its last heartbeat is before ``cutoff``."""
    if job is None or job.state != RUNNING or job.lease is None:
        return False
    beat = aware(job.heartbeat_at)
    return beat is not None and beat < cutoff


def _stale(settings: Settings, table: type[models.Run] | type[models.DurabilityAnalysis],
           cutoff: datetime) -> list[uuid.UUID]:
    with session_factory(settings)() as session:
        return list(session.scalars(select(table.id).where(
            table.state == RUNNING, table.lease.is_not(None),
            table.heartbeat_at < cutoff)))


def _reason(settings: Settings, job: models.LeasedJob) -> str:
    return f"worker {job.worker} silent for more than {settings.heartbeat_timeout_s:g} s"


def _reap_run(session: Session, settings: Settings, run_id: uuid.UUID, cutoff: datetime
              ) -> bool:
    locked = lock_run_and_study(session, run_id)
    if locked is None or not _silent(locked[1], cutoff):
        return False
    study, run = locked
    reason = f"{_reason(settings, run)} in chunk {run.chunks_done}"
    if requeue_run(session, study, run, reason, settings.max_attempts):
        enqueue_chunk(session, run, run.chunks_done)
        log.warning("run %s: %s; requeued, attempt %d", run_id, reason, run.attempts)
    else:
        log.warning("run %s: %s; failed_resource", run_id, reason)
    return True


def _reap_analysis(session: Session, settings: Settings, analysis_id: uuid.UUID,
                   cutoff: datetime) -> bool:
    analysis = lock_analysis(session, analysis_id)
    if analysis is None or not _silent(analysis, cutoff):
        return False
    reason = _reason(settings, analysis)
    if requeue_analysis(analysis, reason, settings.max_attempts):
        enqueue_durability(session, analysis)
        log.warning("durability %s: %s; requeued, attempt %d", analysis_id, reason,
                    analysis.attempts)
    else:
        log.warning("durability %s: %s; failed_resource", analysis_id, reason)
    return True


def reap_stale_jobs(settings: Settings) -> int:
    """Requeue or end every leased job whose worker has been silent for
    ``heartbeat_timeout_s``, then send the outbox rows nobody sent; the number reaped."""
    cutoff = utcnow() - timedelta(seconds=settings.heartbeat_timeout_s)
    reaped = 0
    for run_id in _stale(settings, models.Run, cutoff):
        with write_session(settings) as session:
            reaped += _reap_run(session, settings, run_id, cutoff)
    for analysis_id in _stale(settings, models.DurabilityAnalysis, cutoff):
        with write_session(settings) as session:
            reaped += _reap_analysis(session, settings, analysis_id, cutoff)
    dispatch_pending(settings)
    return reaped


def reap(settings: Settings) -> None:
    """One reaper pass; its errors are logged, never raised (the next pass tries again)."""
    try:
        reap_stale_jobs(settings)
    except Exception:
        log.warning("reaper: pass failed", exc_info=True)


def reaper_loop(settings: Settings, stop: threading.Event) -> None:
    """Reap every ``reaper_interval_s`` until ``stop`` is set."""
    while not stop.wait(settings.reaper_interval_s):
        reap(settings)
