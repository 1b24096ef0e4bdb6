"""The lifecycles of runs, studies and durability analyses: their states and every transition.

Runs and durability analyses are *leased jobs* (:class:`~service.db.models.LeasedJob`), and
one protocol moves both:

* :func:`take_lease` — a worker claims the job: a fresh lease token, ``running``, a heartbeat;
  the first claim counts attempt 1;
* :func:`holds_lease` — only the holder of the current token may commit results;
* :func:`requeue` — after a lost worker (a redelivered message whose lease is held by a dead
  or silent worker, or a silent heartbeat): attempts and generation + 1, lease dropped, or
  the end past ``max_attempts``;
* :func:`redispatch` — a new message that is nobody's fault (the broker lost the message, a
  worker let go of its lease when its broker connection dropped): generation + 1, lease
  dropped, attempts unchanged;
* :func:`end_job` — a terminal state, lease released.

Policies shared by both kinds: a worker that ran out of memory ends the job
``failed_resource`` (a bigger worker may succeed; a resubmission retries it), and past
``max_attempts`` lost workers end it ``failed_resource`` too; a database outage is never a
job's fault (the task is retried until the database is back, ``worker.jobs``).

Rows are always locked in one order, the study first, then its run (``SELECT … FOR UPDATE``;
SQLite serialises writers with ``BEGIN IMMEDIATE``), so the run that ends last moves its
study to a terminal state exactly once (:func:`settle_study`), without a chord.

State machines::

    run:      queued → running → succeeded | failed | failed_resource | cancelled
              (a requeued run stays running until a worker claims its next chunk)
    study:    queued → running → completed | failed | cancelled
    analysis: queued → running → succeeded | failed | failed_resource
              (a requeued analysis goes back to queued)
"""

from __future__ import annotations

import uuid
from enum import StrEnum
from typing import Literal

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from service.db import models
from service.db.models import utcnow
from service.outbox import enqueue_chunk


class RunState(StrEnum):
    """States of a run (``runs.state``)."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    failed_resource = "failed_resource"
    cancelled = "cancelled"


class StudyState(StrEnum):
    """States of a study (``studies.state``)."""

    queued = "queued"
    running = "running"
    completed = "completed"
    failed = "failed"
    cancelled = "cancelled"


class AnalysisState(StrEnum):
    """States of a durability analysis (``durability_analyses.state``)."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    failed_resource = "failed_resource"


#: What a durability analysis covers: one run, or every run of a study.
AnalysisScope = Literal["run", "study"]

TERMINAL_RUN_STATES = frozenset({RunState.succeeded, RunState.failed, RunState.failed_resource,
                                 RunState.cancelled})
LIVE_RUN_STATES = frozenset({RunState.queued, RunState.running})
TERMINAL_STUDY_STATES = frozenset({StudyState.completed, StudyState.failed,
                                   StudyState.cancelled})
TERMINAL_ANALYSIS_STATES = frozenset({AnalysisState.succeeded, AnalysisState.failed,
                                      AnalysisState.failed_resource})
LIVE_ANALYSIS_STATES = frozenset({AnalysisState.queued, AnalysisState.running})

#: The state of a leased job, the same word in both lifecycles.
RUNNING = "running"
if not RUNNING == RunState.running.value == AnalysisState.running.value:  # pragma: no cover
    raise RuntimeError("runs and analyses must call a leased job by the same state")




# --------------------------------------------------------------------------------------------
# Leases: one protocol for every job kind
# --------------------------------------------------------------------------------------------


def take_lease(job: models.LeasedJob, worker: str) -> str:
    """Claim ``job`` (its row locked) for ``worker``: a fresh lease token, state running, a
    heartbeat now; the first claim starts attempt 1. Returns the token."""
    now = utcnow()
    token = uuid.uuid4().hex
    if job.attempts == 0:
        job.attempts = 1
    job.lease, job.state, job.worker = token, RUNNING, worker
    job.heartbeat_at, job.started_at = now, job.started_at or now
    return token


def holds_lease(job: models.LeasedJob | None, token: str) -> bool:
    """Whether ``token`` is ``job``'s current lease (and the job still runs)."""
    return job is not None and job.state == RUNNING and job.lease == token


def requeue(job: models.LeasedJob, reason: str, max_attempts: int) -> bool:
    """After a lost worker (the row locked): a new attempt (attempts and generation + 1, lease
    dropped, heartbeat reset; True), or False when ``max_attempts`` attempts have started
    (the caller ends the job ``failed_resource`` with :func:`attempts_exhausted`)."""
    if job.attempts >= max_attempts:
        return False
    job.lease = None
    job.generation += 1
    job.attempts += 1
    job.heartbeat_at = utcnow()
    job.error = reason
    return True


def redispatch(job: models.LeasedJob, reason: str) -> None:
    """A new dispatch that is not the job's fault (its message was lost, or its worker let go
    of the lease): generation + 1, so older copies of the message become stale; lease dropped,
    heartbeat reset, attempts unchanged. The caller queues the new message."""
    job.lease = None
    job.generation += 1
    job.heartbeat_at = utcnow()
    job.error = reason


def attempts_exhausted(job: models.LeasedJob, reason: str, max_attempts: int) -> str:
    """The error of a job whose worker was lost ``max_attempts`` times."""
    return (f"{reason}; {job.attempts} attempts started, max_attempts={max_attempts} "
            f"(killed or out of memory?)")


def end_job(job: models.LeasedJob, state: str, error: str = "") -> None:
    """Move ``job`` to the terminal ``state`` with ``error``; lease released."""
    job.state, job.error, job.lease = state, error, None
    job.finished_at = utcnow()


# --------------------------------------------------------------------------------------------
# Locks (always the study before its run)
# --------------------------------------------------------------------------------------------


def lock_study(session: Session, study_id: uuid.UUID) -> models.Study | None:
    """The study row, locked for this transaction (always before its runs), refreshed."""
    query = select(models.Study).where(models.Study.id == study_id).with_for_update()
    return session.scalars(query.execution_options(populate_existing=True)).one_or_none()


def lock_run(session: Session, run_id: uuid.UUID) -> models.Run | None:
    """The run row, locked for this transaction (after its study), refreshed."""
    query = select(models.Run).where(models.Run.id == run_id).with_for_update()
    return session.scalars(query.execution_options(populate_existing=True)).one_or_none()


def lock_run_and_study(session: Session, run_id: uuid.UUID
                       ) -> tuple[models.Study, models.Run] | None:
    """The run and its study, both locked in the order above; None if either is gone."""
    run = session.get(models.Run, run_id)
    if run is None:
        return None
    study = lock_study(session, run.study_id)
    locked = lock_run(session, run_id)
    return None if study is None or locked is None else (study, locked)


def lock_analysis(session: Session, analysis_id: uuid.UUID) -> models.DurabilityAnalysis | None:
    """The analysis row, locked for this transaction, refreshed."""
    query = (select(models.DurabilityAnalysis).where(models.DurabilityAnalysis.id == analysis_id)
             .with_for_update().execution_options(populate_existing=True))
    return session.scalars(query).one_or_none()


# --------------------------------------------------------------------------------------------
# Runs and studies
# --------------------------------------------------------------------------------------------


def end_run(session: Session, study: models.Study, run: models.Run, state: RunState,
            error: str = "") -> None:
    """Move ``run`` to the terminal ``state`` (lease released), hand its results to (or
    release) the runs waiting for it (:func:`service.reuse.on_run_end`), and settle its
    study."""
    from service.reuse import on_run_end  # reuse imports this module

    end_job(run, state, error)
    session.flush()
    on_run_end(session, run)
    settle_study(session, study)


def requeue_run(session: Session, study: models.Study, run: models.Run, reason: str,
                max_attempts: int) -> bool:
    """After a lost worker: a new attempt from the checkpoint (True; the caller either goes on
    with the message in hand or queues the next chunk with
    :func:`~service.outbox.enqueue_chunk`), or ``failed_resource`` once ``max_attempts``
    executions have started (False)."""
    if not requeue(run, reason, max_attempts):
        end_run(session, study, run, RunState.failed_resource,
                attempts_exhausted(run, reason, max_attempts))
        return False
    return True


def settle_study(session: Session, study: models.Study) -> str:
    """Move a study whose runs are all terminal to cancelled / completed / failed, and a queued
    study with a running run to running (the study row must be locked by this transaction);
    its state either way."""
    session.flush()
    counts = run_state_counts(session, study.id)
    live = sum(counts.get(s, 0) for s in LIVE_RUN_STATES)
    if live == 0 and study.state not in TERMINAL_STUDY_STATES:
        if study.cancel_requested:
            study.state = StudyState.cancelled
        elif counts.get(RunState.succeeded, 0) == study.n_runs:
            study.state = StudyState.completed
        else:
            study.state = StudyState.failed
        study.finished = utcnow()
    elif live and counts.get(RunState.running, 0) and study.state == StudyState.queued:
        study.state = StudyState.running
    return study.state


def run_state_counts(session: Session, study_id: uuid.UUID) -> dict[str, int]:
    """Runs of the study per state (states without runs left out)."""
    rows = session.execute(select(models.Run.state, func.count()).where(
        models.Run.study_id == study_id).group_by(models.Run.state)).all()
    return {state: int(n) for state, n in rows}


def study_progress(session: Session, study: models.Study) -> dict[str, int]:
    """Runs per state (every state, zeros included) and points and chunks done / total."""
    progress = {state.value: 0 for state in RunState}
    sums = ["points_done", "points_total", "chunks_done", "chunks_total"]
    progress.update(dict.fromkeys(sums, 0))
    run = models.Run
    rows = session.execute(select(  # one grouped query: the status route is the hottest
        run.state, func.count(), func.sum(run.points_done), func.sum(run.points_total),
        func.sum(run.chunks_done), func.sum(run.chunks_total),
    ).where(run.study_id == study.id).group_by(run.state)).all()
    for state, n, *totals in rows:
        progress[state] = int(n)
        for name, value in zip(sums, totals, strict=True):
            progress[name] += int(value or 0)
    progress["runs_total"] = study.n_runs
    return progress


def cancel_study(session: Session, study: models.Study) -> None:
    """Request cancellation: runs no worker holds (queued, or between two chunks) become
    cancelled now, whatever the broker still holds for them (their messages are skipped);
    runs a worker computes stop when their chunk commits (or, if that worker is lost, when
    the reaper finds them). The study is cancelled once no run is live. Flushes, never
    commits."""
    locked = lock_study(session, study.id)
    if locked is None or locked.state in TERMINAL_STUDY_STATES:
        return
    locked.cancel_requested = True
    unheld = (models.Run.study_id == locked.id, models.Run.state.in_(LIVE_RUN_STATES),
              models.Run.lease.is_(None))
    from service.reuse import release_twins_of, waiting_flag  # reuse imports this module

    rows = session.execute(select(models.Run.id, models.Run.checkpoint).where(*unheld)).all()
    ended = [run_id for run_id, _ in rows]
    session.execute(update(models.Run).where(*unheld).values(
        state=RunState.cancelled, finished_at=utcnow(), lease=None,
    ).execution_options(synchronize_session=False))
    if waiting := [run_id for run_id, checkpoint in rows if waiting_flag(checkpoint)]:
        session.execute(update(models.Run).where(models.Run.id.in_(waiting)).values(
            reused_from=None).execution_options(synchronize_session=False))  # copied nothing
    release_twins_of(session, ended)  # twins elsewhere waiting for a run cancelled here
    settle_study(session, locked)
    session.flush()


def resubmit_failed(session: Session, study: models.Study) -> int:
    """Queue the failed and failed_resource runs again (attempts reset, resuming from their
    checkpoints, a new generation) with new outbox messages, and send the live runs no worker
    holds a new message too (a lost message must not make a study unrecoverable; older
    copies become stale); the study runs again. A study whose cancellation was requested is
    left alone (0). The number of runs sent. Flushes, never commits."""
    locked = lock_study(session, study.id)
    if locked is None or locked.cancel_requested:
        return 0
    runs = session.scalars(select(models.Run).where(
        models.Run.study_id == locked.id,
        models.Run.state.in_((RunState.failed, RunState.failed_resource))
        | (models.Run.state.in_(LIVE_RUN_STATES) & models.Run.lease.is_(None)),
    ).order_by(models.Run.index).with_for_update().execution_options(
        populate_existing=True)).all()
    from service.reuse import is_waiting  # reuse imports this module

    runs = [run for run in runs if not is_waiting(run)]  # they have no message to resend
    for run in runs:
        if run.state in LIVE_RUN_STATES:
            redispatch(run, "resubmitted")
        else:
            run.lease, run.generation = None, run.generation + 1
            run.state, run.attempts, run.error, run.finished_at = RunState.queued, 0, "", None
        enqueue_chunk(session, run, run.chunks_done)
    if runs and locked.state in TERMINAL_STUDY_STATES:
        locked.state, locked.finished = StudyState.running, None
    session.flush()
    return len(runs)


# --------------------------------------------------------------------------------------------
# Durability analyses
# --------------------------------------------------------------------------------------------


def requeue_analysis(analysis: models.DurabilityAnalysis, reason: str, max_attempts: int
                     ) -> bool:
    """After a lost worker: queued again for a new attempt (True; the caller goes on with the
    message in hand or sends a new one with :func:`~service.outbox.enqueue_durability`), or
    ``failed_resource`` once ``max_attempts`` attempts have started (False)."""
    if not requeue(analysis, reason, max_attempts):
        end_job(analysis, AnalysisState.failed_resource,
                attempts_exhausted(analysis, reason, max_attempts))
        return False
    analysis.state = AnalysisState.queued
    return True
