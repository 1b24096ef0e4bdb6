"""Getting work to workers: the outbox drain, the embedded pool and the reaper.

Work is written as :class:`~service.db.models.OutboxMessage` rows in the same transaction as
the runs it concerns; :func:`dispatch_pending` sends them *after* that commit (service.md
§4.3). Distributed mode (``HYPODYN_BROKER_URL`` set) sends each by task name to its queue
with the deterministic task id ``<run_id>:<chunk>:<attempt>``; embedded mode hands it to an
in-process thread pool running the same job functions the Celery tasks call.

The reaper (:func:`reap_stale_runs`) requeues running runs whose lease-holding worker stopped
beating, from their checkpoint, does the same for durability analyses
(:func:`reap_stale_analyses`), and re-dispatches outbox rows nobody sent. It runs every
``reaper_interval_s``: in a thread of the embedded pool, and in distributed mode in the main
process of every Celery worker, on the worker's event-loop timer
(``worker.celery_app.ReaperStep``; not a thread, so no lock is held across the pool's fork).
Any number of reapers may run at once: each transition re-checks its rows under their locks.
"""

from __future__ import annotations

import logging
import os
import threading
import uuid
from concurrent.futures import Future, ThreadPoolExecutor
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.db import models
from service.db.session import session_factory, write_session
from service.settings import Settings
from service.studies import (
    RUN_CHUNK_TASK,
    add_chunk_message,
    checkpoint,
    lock_run,
    lock_study,
    requeue_run,
    utcnow,
)

if TYPE_CHECKING:
    from celery import Celery

log = logging.getLogger(__name__)

#: The Celery task that synthesizes and caches a dataset's mesh parameters.
MESH_TASK = "hypodyn.synthesize_mesh"
#: The Celery task that computes a durability analysis from stored tooth histories.
DURABILITY_TASK = "hypodyn.durability"
#: Queue of each task: short work (mesh synthesis, durability) and long sweeps never share a
#: worker pool (§4.2).
TASK_QUEUES = {MESH_TASK: "mesh", DURABILITY_TASK: "mesh", RUN_CHUNK_TASK: "sweeps"}
#: Outbox rows sent per transaction.
DISPATCH_BATCH = 200


def task_id(message: models.OutboxMessage) -> str:
    """``<run_id>:<chunk>:<attempt>`` for a chunk (attempt: the run's dispatch generation),
    ``<analysis_id>:durability:<attempt>`` for a durability analysis, the outbox row id
    otherwise."""
    p = message.payload
    if message.task == RUN_CHUNK_TASK:
        return f"{p['run_id']}:{p['chunk']}:{p['attempt']}"
    if message.task == DURABILITY_TASK:
        return f"{p['analysis_id']}:durability:{p['attempt']}"
    return str(message.id)


def attempt_of(task_id: str | None) -> int | None:
    """The attempt (generation) of a chunk's task id, None for other ids."""
    parts = (task_id or "").split(":")
    return int(parts[2]) if len(parts) == 3 and parts[2].isdigit() else None


def enqueue_mesh_synthesis(session: Session, dataset_id: uuid.UUID, model: str = "multi",
                           torque: float | None = None) -> models.OutboxMessage:
    """Queue a mesh-parameter synthesis of a dataset (sent after the caller commits)."""
    message = models.OutboxMessage(task=MESH_TASK, payload={
        "dataset_id": str(dataset_id), "model": model, "torque": torque})
    session.add(message)
    return message


def enqueue_durability(session: Session, analysis_id: uuid.UUID, generation: int
                       ) -> models.OutboxMessage:
    """Queue durability analysis ``analysis_id`` at dispatch ``generation`` (sent after the
    caller commits)."""
    message = models.OutboxMessage(task=DURABILITY_TASK, payload={
        "analysis_id": str(analysis_id), "attempt": generation})
    session.add(message)
    return message


# --------------------------------------------------------------------------------------------
# Sending
# --------------------------------------------------------------------------------------------

_producers: dict[tuple[int, str], Celery] = {}


def _producer(settings: Settings) -> Celery:
    """A Celery app for sending, one per process and broker (none crosses a fork)."""
    assert settings.broker_url is not None
    key = (os.getpid(), settings.broker_url)
    if key not in _producers:
        from worker.celery_app import make_celery

        _producers[key] = make_celery(settings, set_as_current=False)
    return _producers[key]


def _send(settings: Settings, message: models.OutboxMessage) -> None:
    kwargs = {k: v for k, v in message.payload.items() if k != "attempt"}
    if settings.mode == "embedded":
        pool = _pool
        if pool is None:
            raise RuntimeError("the embedded pool is not running")
        pool.submit(message.task, kwargs, attempt_of(task_id(message)))
    else:
        _producer(settings).send_task(message.task, kwargs=kwargs, task_id=task_id(message),
                                      queue=TASK_QUEUES[message.task])


def _dispatch_batch(settings: Settings) -> tuple[int, bool]:
    with write_session(settings) as session:
        rows = session.scalars(
            select(models.OutboxMessage).where(models.OutboxMessage.dispatched_at.is_(None))
            .order_by(models.OutboxMessage.created, models.OutboxMessage.id)
            .limit(DISPATCH_BATCH).with_for_update(skip_locked=True)).all()
        for n, row in enumerate(rows):
            if row.task not in TASK_QUEUES:
                log.error("outbox %s: unknown task %r, dropped", row.id, row.task)
            else:
                try:
                    _send(settings, row)
                except Exception:
                    log.warning("outbox: sending failed, %d rows left for the reaper",
                                len(rows) - n, exc_info=True)
                    return n, False  # the rows sent so far commit as dispatched
            row.dispatched_at = utcnow()
        return len(rows), len(rows) == DISPATCH_BATCH


def dispatch_pending(settings: Settings) -> int:
    """Send every undispatched outbox row (call it after the commit that wrote them); the
    number sent. Concurrent callers never send a row twice (rows locked, SKIP LOCKED). In
    embedded mode without a running pool nothing is sent (the pool drains at start)."""
    if settings.mode == "embedded" and _pool is None:
        return 0
    sent = 0
    while True:
        n, more = _dispatch_batch(settings)
        sent += n
        if not more:
            return sent


# --------------------------------------------------------------------------------------------
# The reaper
# --------------------------------------------------------------------------------------------


def _aware(t: datetime | None) -> datetime | None:
    return t.replace(tzinfo=UTC) if t is not None and t.tzinfo is None else t


def reap_stale_runs(settings: Settings) -> int:
    """Requeue (attempts + 1, from the checkpoint) or fail as ``failed_resource`` (past
    ``max_attempts``) the running runs whose lease holder has not beaten for
    ``heartbeat_timeout_s``; then dispatch outbox rows never sent. The number reaped.

    A running run between chunks (no lease: its next chunk waits in the queue) is not stale.
    """
    cutoff = utcnow() - timedelta(seconds=settings.heartbeat_timeout_s)
    with session_factory(settings)() as session:
        candidates = session.execute(select(models.Run.id, models.Run.study_id).where(
            models.Run.state == "running", models.Run.heartbeat_at < cutoff)).all()
    reaped = 0
    for run_id, study_id in candidates:
        with write_session(settings) as session:
            study = lock_study(session, study_id)
            run = lock_run(session, run_id)
            if study is None or run is None or run.state != "running":
                continue
            beat = _aware(run.heartbeat_at)
            lease = checkpoint(run).get("lease")
            if lease is None or beat is None or beat >= cutoff:
                continue
            reason = (f"worker {lease.get('worker')} silent for more than "
                      f"{settings.heartbeat_timeout_s:g} s in chunk {lease.get('chunk')}")
            if requeue_run(session, study, run, reason, settings.max_attempts):
                add_chunk_message(session, run, run.chunks_done)
                log.warning("run %s: %s; requeued, attempt %d", run_id, reason, run.attempts)
            else:
                log.warning("run %s: %s; failed_resource", run_id, reason)
            reaped += 1
    reaped += reap_stale_analyses(settings)
    dispatch_pending(settings)
    return reaped


def reap_stale_analyses(settings: Settings) -> int:
    """Queue again (a new attempt) or fail past ``max_attempts`` the running durability
    analyses whose worker has not beaten for ``heartbeat_timeout_s``; the number reaped. The
    new messages are sent by the caller's :func:`dispatch_pending`."""
    from service.durability import lock_analysis, requeue_analysis

    cutoff = utcnow() - timedelta(seconds=settings.heartbeat_timeout_s)
    table = models.DurabilityAnalysis
    with session_factory(settings)() as session:
        candidates = session.scalars(select(table.id).where(
            table.state == "running", table.heartbeat_at < cutoff)).all()
    reaped = 0
    for analysis_id in candidates:
        with write_session(settings) as session:
            analysis = lock_analysis(session, analysis_id)
            beat = None if analysis is None else _aware(analysis.heartbeat_at)
            if (analysis is None or analysis.state != "running" or analysis.lease is None
                    or beat is None or beat >= cutoff):
                continue
            reason = (f"worker {analysis.worker} silent for more than "
                      f"{settings.heartbeat_timeout_s:g} s")
            requeued = requeue_analysis(analysis, reason, settings.max_attempts)
            if requeued:
                enqueue_durability(session, analysis.id, analysis.generation)
            log.warning("durability %s: %s; %s", analysis_id, reason,
                        "requeued" if requeued else "failed")
            reaped += 1
    return reaped


def reaper_loop(settings: Settings, stop: threading.Event) -> None:
    """Reap every ``reaper_interval_s`` until ``stop`` is set (errors are logged, not fatal)."""
    while not stop.wait(settings.reaper_interval_s):
        try:
            reap_stale_runs(settings)
        except Exception:
            log.warning("reaper: pass failed", exc_info=True)


# --------------------------------------------------------------------------------------------
# The embedded pool
# --------------------------------------------------------------------------------------------


def run_job(settings: Settings, task: str, kwargs: dict[str, Any], attempt: int | None) -> str:
    """Run one job of the embedded pool: the function the Celery task of that name calls."""
    try:
        from worker import jobs

        if task == RUN_CHUNK_TASK:
            outcome = jobs.execute_chunk(settings, kwargs["run_id"], kwargs["chunk"],
                                         attempt=attempt)
        elif task == DURABILITY_TASK:
            from worker.durability import execute_durability

            outcome = execute_durability(settings, kwargs["analysis_id"], attempt=attempt)
        else:
            outcome = jobs.synthesize_mesh(settings, **kwargs)
        log.info("%s %s: %s", task, kwargs, outcome)
        return outcome
    except Exception as exc:
        log.exception("%s %s failed", task, kwargs)
        if task == RUN_CHUNK_TASK:
            from worker.jobs import fail_unexpected

            fail_unexpected(settings, kwargs["run_id"], exc)
        elif task == DURABILITY_TASK:
            from worker.durability import fail_unexpected_analysis

            fail_unexpected_analysis(settings, kwargs["analysis_id"], exc)
        return "failed"


class EmbeddedPool:
    """``embedded_workers`` threads running jobs, plus the reaper thread."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.executor = ThreadPoolExecutor(max_workers=settings.embedded_workers,
                                           thread_name_prefix="hypodyn-job")
        self.stop_event = threading.Event()
        self.reaper = threading.Thread(target=reaper_loop, args=(settings, self.stop_event),
                                       name="hypodyn-reaper", daemon=True)

    def submit(self, task: str, kwargs: dict[str, Any], attempt: int | None) -> Future[str]:
        return self.executor.submit(run_job, self.settings, task, kwargs, attempt)

    def close(self) -> None:
        self.stop_event.set()
        self.reaper.join(timeout=30)
        self.executor.shutdown(wait=True, cancel_futures=True)


_pool: EmbeddedPool | None = None
_pool_lock = threading.Lock()


def _recover(settings: Settings) -> None:
    """Embedded mode is one process: runs it left live get their next chunk queued again,
    and a lease left by a dead pool counts as a lost worker."""
    with write_session(settings) as session:
        pending = {str(p.get("run_id")) for p in session.scalars(
            select(models.OutboxMessage.payload).where(
                models.OutboxMessage.dispatched_at.is_(None),
                models.OutboxMessage.task == RUN_CHUNK_TASK))}
        live = session.execute(select(models.Run.id, models.Run.study_id).where(
            models.Run.state.in_(("queued", "running")))).all()
        for run_id, study_id in live:
            study, run = lock_study(session, study_id), lock_run(session, run_id)
            if study is None or run is None or str(run.id) in pending:
                continue
            if checkpoint(run).get("lease") is not None and not requeue_run(
                    session, study, run, "the embedded pool restarted", settings.max_attempts):
                continue
            add_chunk_message(session, run, run.chunks_done)
        _recover_analyses(session, settings)


def _recover_analyses(session: Session, settings: Settings) -> None:
    """Durability analyses a previous embedded pool left live get a message again (a lease
    left behind counts as a lost worker: a new attempt, or failed past max_attempts)."""
    from service.durability import lock_analysis, requeue_analysis

    pending = {str(p.get("analysis_id")) for p in session.scalars(
        select(models.OutboxMessage.payload).where(
            models.OutboxMessage.dispatched_at.is_(None),
            models.OutboxMessage.task == DURABILITY_TASK))}
    live = session.scalars(select(models.DurabilityAnalysis.id).where(
        models.DurabilityAnalysis.state.in_(("queued", "running")))).all()
    for analysis_id in live:
        analysis = lock_analysis(session, analysis_id)
        if analysis is None or str(analysis.id) in pending:
            continue
        if analysis.lease is None or requeue_analysis(analysis, "the embedded pool restarted",
                                                      settings.max_attempts):
            enqueue_durability(session, analysis.id, analysis.generation)


def start_embedded_pool(settings: Settings) -> None:
    """Start the in-process pool and its reaper (idempotent), recover work a previous pool
    left, and drain the outbox."""
    global _pool
    with _pool_lock:
        if _pool is not None:
            return
        _recover(settings)
        _pool = EmbeddedPool(settings)
        _pool.reaper.start()
    dispatch_pending(settings)


def stop_embedded_pool() -> None:
    """Stop the reaper, let running chunks finish and drop queued ones (their runs resume
    from the checkpoint at the next start)."""
    global _pool
    with _pool_lock:
        pool, _pool = _pool, None
    if pool is not None:
        pool.close()
