"""The embedded pool: the workers of ``hypodyn serve`` without a broker, in-process threads.

:func:`start_embedded_pool` starts ``embedded_workers`` job threads and the reaper thread,
registers the pool as this process's outbox transport (:mod:`service.outbox`), gives work a
previous pool left unfinished its message again (:func:`recover`), and drains the outbox. The
pool runs the same jobs as the Celery workers (:data:`worker.jobs.JOBS`) under the same
policy (:func:`worker.jobs.run_job`): a message that meets a database outage is retried with
the same backoff. :func:`stop_embedded_pool` stops the reaper, lets running chunks finish and
drops queued messages (their jobs resume from the database at the next start).

Embedded mode is one process per database: a lease found at start-up belongs to a pool that
is gone, which counts as a lost worker.
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.db import models
from service.db.session import write_session
from service.lifecycle import (
    LIVE_ANALYSIS_STATES,
    LIVE_RUN_STATES,
    lock_analysis,
    lock_run_and_study,
    requeue_analysis,
    requeue_run,
)
from service.outbox import (
    DURABILITY_TASK,
    RUN_CHUNK_TASK,
    clear_transport,
    dispatch_pending,
    enqueue_chunk,
    enqueue_durability,
    pending_jobs,
    set_transport,
)
from service.reuse import is_waiting
from service.settings import Settings
from worker.jobs import RETRIED_ERRORS, retry_delay, run_job
from worker.reaper import reaper_loop

log = logging.getLogger(__name__)

#: Why a lease found at start-up is a lost worker.
RESTARTED = "the embedded pool restarted"


class EmbeddedPool:
    """``embedded_workers`` threads running jobs, plus the reaper thread; an outbox
    transport."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.executor = ThreadPoolExecutor(max_workers=settings.embedded_workers,
                                           thread_name_prefix="hypodyn-job")
        self.stop_event = threading.Event()
        self._in_flight: dict[str, int] = {}  # task id → messages queued or running
        self._in_flight_lock = threading.Lock()
        self.reaper = threading.Thread(target=reaper_loop, args=(settings, self.stop_event),
                                       name="hypodyn-reaper", daemon=True)

    def send(self, task: str, kwargs: dict[str, Any], *, task_id: str, queue: str,
             attempt: int) -> None:
        """Run ``task`` on a job thread (the outbox transport's operation)."""
        self.submit(task, kwargs, attempt, task_id=task_id)

    def in_flight(self) -> frozenset[str]:
        """The task ids of the messages queued or running on the job threads."""
        with self._in_flight_lock:
            return frozenset(self._in_flight)

    def submit(self, task: str, kwargs: dict[str, Any], attempt: int | None,
               retries: int = 0, task_id: str = "") -> Future[str]:
        """Run one message on a job thread; its future outcome."""
        with self._in_flight_lock:
            self._in_flight[task_id] = self._in_flight.get(task_id, 0) + 1
        try:
            return self.executor.submit(self._run, task, kwargs, attempt, retries, task_id)
        except BaseException:
            self._done(task_id)
            raise

    def _done(self, task_id: str) -> None:
        with self._in_flight_lock:
            left = self._in_flight.pop(task_id, 1) - 1
            if left > 0:
                self._in_flight[task_id] = left

    def _run(self, task: str, kwargs: dict[str, Any], attempt: int | None, retries: int,
             task_id: str) -> str:
        try:
            return run_job(self.settings, task, kwargs, attempt, retry=retries > 0)
        except RETRIED_ERRORS:
            delay = retry_delay(retries)
            log.warning("%s %s: database unavailable, retry %d in %g s", task, kwargs,
                        retries + 1, delay, exc_info=True)
            if not self.stop_event.wait(delay):
                try:
                    self.submit(task, kwargs, attempt, retries + 1, task_id=task_id)
                except RuntimeError:  # the pool shut down meanwhile: the next start recovers
                    pass
            return "retrying"
        finally:
            self._done(task_id)

    def close(self) -> None:
        self.stop_event.set()
        self.reaper.join(timeout=30)
        self.executor.shutdown(wait=True, cancel_futures=True)


_pool: EmbeddedPool | None = None
_pool_lock = threading.Lock()


def recover(settings: Settings) -> None:
    """Give live runs and analyses a previous pool left their message again (a lease left
    behind counts as a lost worker: a new attempt, or failed_resource past max_attempts)."""
    with write_session(settings) as session:
        _recover_runs(session, settings)
        _recover_analyses(session, settings)


def _recover_runs(session: Session, settings: Settings) -> None:
    pending = pending_jobs(session, RUN_CHUNK_TASK)
    live = session.scalars(select(models.Run.id).where(
        models.Run.state.in_(LIVE_RUN_STATES))).all()
    for run_id in live:
        locked = lock_run_and_study(session, run_id)
        if locked is None or run_id in pending:
            continue
        study, run = locked
        if is_waiting(run):  # a waiting twin has no message (service.reuse)
            continue
        if run.lease is None or requeue_run(session, study, run, RESTARTED,
                                            settings.max_attempts):
            enqueue_chunk(session, run, run.chunks_done)


def _recover_analyses(session: Session, settings: Settings) -> None:
    pending = pending_jobs(session, DURABILITY_TASK)
    live = session.scalars(select(models.DurabilityAnalysis.id).where(
        models.DurabilityAnalysis.state.in_(LIVE_ANALYSIS_STATES))).all()
    for analysis_id in live:
        analysis = lock_analysis(session, analysis_id)
        if analysis is None or analysis_id in pending:
            continue
        if analysis.lease is None or requeue_analysis(analysis, RESTARTED,
                                                      settings.max_attempts):
            enqueue_durability(session, analysis)


def start_embedded_pool(settings: Settings) -> None:
    """Start the in-process pool and its reaper (idempotent), register it as the outbox
    transport, recover work a previous pool left, and drain the outbox."""
    global _pool
    with _pool_lock:
        if _pool is not None:
            return
        recover(settings)
        _pool = EmbeddedPool(settings)
        set_transport(_pool)
        _pool.reaper.start()
    dispatch_pending(settings)


def stop_embedded_pool() -> None:
    """Stop the reaper, let running chunks finish and drop queued ones (their runs resume
    from the checkpoint at the next start)."""
    global _pool
    with _pool_lock:
        pool, _pool = _pool, None
    if pool is not None:
        clear_transport(pool)
        pool.close()
