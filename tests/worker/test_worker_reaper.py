"""The reaper: a running run whose lease holder stopped beating is requeued from its
checkpoint (attempts + 1) or, past max_attempts, fails as failed_resource; runs between
chunks and fresh runs are left alone; outbox rows nobody sent are dispatched."""

from __future__ import annotations

import uuid
from datetime import timedelta

import pytest
from sqlalchemy import select

from service.db import models
from service.db.models import utcnow
from service.db.session import session_factory, write_session
from service.settings import Settings
from tests.kit.databases import count, runs_of
from tests.kit.studies import Submit, nltv_spec
from tests.kit.waits import assert_exactly_once, wait_for_study
from worker.chunk import execute_chunk
from worker.embedded import start_embedded_pool
from worker.reaper import reap_stale_jobs

pytestmark = pytest.mark.integration

TIMEOUT_S = 5.0


def _fast(settings: Settings) -> Settings:
    return settings.model_copy(update={"heartbeat_timeout_s": TIMEOUT_S})


def _stale(settings: Settings, run_id: uuid.UUID, attempts: int, lease: bool = True,
           age_s: float = 3 * TIMEOUT_S) -> None:
    """As if a worker claimed (or finished) a chunk of the run ``age_s`` ago and died."""
    with write_session(settings) as session:
        run = session.get_one(models.Run, run_id)
        run.lease = "dead" if lease else None
        run.worker, run.state, run.attempts = "gone:7/MainThread", "running", attempts
        run.heartbeat_at = run.started_at = utcnow() - timedelta(seconds=age_s)


def _run(settings: Settings, run_id: uuid.UUID) -> models.Run:
    with session_factory(settings)() as session:
        return session.get_one(models.Run, run_id)


def test_a_silent_lease_holder_is_requeued_from_the_checkpoint(db: Settings,
                                                               submit: Submit) -> None:
    settings = _fast(db)
    study_id = submit(settings, nltv_spec(n_runs=1, n=4), dispatch=False)
    (run,) = runs_of(settings, study_id)
    assert execute_chunk(settings, run.id, 0, attempt=1) == "done"  # chunk 0 of 2
    _stale(settings, run.id, attempts=1)
    assert reap_stale_jobs(settings).reaped == 1  # embedded pool not running: nothing dispatched
    after = _run(settings, run.id)
    assert (after.state, after.attempts, after.chunks_done) == ("running", 2, 1)
    assert after.lease is None and after.generation == 2
    assert after.error == (f"worker gone:7/MainThread silent for more than {TIMEOUT_S:g} s "
                           "in chunk 1")
    with session_factory(settings)() as session:
        queued = session.scalars(select(models.OutboxMessage).where(
            models.OutboxMessage.dispatched_at.is_(None))).all()
    # the submission's and chunk 1's messages (never sent: no pool) are stale now
    assert sorted((m.payload["chunk"], m.payload["attempt"]) for m in queued) == [
        (0, 1), (1, 1), (1, 2)]
    assert reap_stale_jobs(settings).reaped == 0  # no lease any more: not stale again
    start_embedded_pool(settings)  # drains the outbox; chunk 1 completes the run
    assert wait_for_study(settings, study_id) == "completed"
    assert _run(settings, run.id).attempts == 2
    assert_exactly_once(settings, study_id, points_per_run=4)


def test_past_max_attempts_the_run_fails_as_failed_resource(db: Settings,
                                                             submit: Submit) -> None:
    settings = _fast(db)
    study_id = submit(settings, nltv_spec(n_runs=1, n=2), dispatch=False)
    (run,) = runs_of(settings, study_id)
    _stale(settings, run.id, attempts=settings.max_attempts)
    assert reap_stale_jobs(settings).reaped == 1
    after = _run(settings, run.id)
    assert (after.state, after.attempts) == ("failed_resource", settings.max_attempts)
    assert after.error == (f"worker gone:7/MainThread silent for more than {TIMEOUT_S:g} s in "
                           "chunk 0; 3 attempts started, max_attempts=3 (killed or out of "
                           "memory?)")
    assert wait_for_study(settings, study_id, timeout=1) == "failed"
    assert count(settings, models.OutboxMessage) == 1  # only the submission's


def test_runs_between_chunks_and_fresh_runs_are_not_stale(db: Settings, submit: Submit) -> None:
    settings = _fast(db)
    study_id = submit(settings, nltv_spec(n_runs=2, n=2), dispatch=False)
    waiting, fresh = runs_of(settings, study_id)
    _stale(settings, waiting.id, attempts=1, lease=False)  # next chunk waits in the queue
    _stale(settings, fresh.id, attempts=1, age_s=TIMEOUT_S / 5)
    assert reap_stale_jobs(settings).reaped == 0
    assert {(r.state, r.attempts) for r in runs_of(settings, study_id)} == {("running", 1)}


def test_outbox_rows_nobody_sent_are_dispatched(db: Settings, submit: Submit) -> None:
    start_embedded_pool(db)
    study_id = submit(db, nltv_spec(n_runs=2, n=2), dispatch=False)  # the sender "crashed"
    assert reap_stale_jobs(db).reaped == 0
    assert wait_for_study(db, study_id) == "completed"
    assert_exactly_once(db, study_id, points_per_run=2)
