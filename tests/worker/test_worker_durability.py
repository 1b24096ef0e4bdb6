"""The durability job on real databases (SQLite and PostgreSQL), driven by hand: it is
idempotent (a duplicate or stale message changes nothing), a worker lost mid-analysis costs one
attempt (the reaper or a redelivery starts the next; past max_attempts the analysis ends
failed_resource, like a run),
an embedded pool that restarts picks up what the last one left, and an input the library
rejects ends the analysis failed with the located message."""

from __future__ import annotations

import time
import uuid
from datetime import timedelta
from typing import Any

import pytest

from service.db import models
from service.db.models import utcnow
from service.db.session import session_factory, write_session
from service.durability.request import DurabilityRequest
from service.durability.targets import submit_durability
from service.lifecycle import TERMINAL_ANALYSIS_STATES, lock_analysis
from service.settings import Settings
from tests.kit.databases import count
from tests.kit.studies import Submit, torque_study_spec
from tests.kit.waits import wait_for_study
from worker.durability import execute_durability
from worker.embedded import start_embedded_pool, stop_embedded_pool
from worker.reaper import reap_stale_jobs

pytestmark = pytest.mark.integration

#: Damage rows of a default analysis: 2 Miner variants × (11 + 41 teeth) × 2 flanks × 2 modes.
ROWS = 2 * (11 + 41) * 2 * 2


def _finished_study(db: Settings, submit: Submit) -> uuid.UUID:
    start_embedded_pool(db)
    study_id = submit(db, torque_study_spec())
    assert wait_for_study(db, study_id) == "completed"
    stop_embedded_pool()  # from here on the job is driven by hand
    return study_id


def _analysis(db: Settings, study_id: uuid.UUID, **changes: Any) -> uuid.UUID:
    """A queued analysis of the whole study (its message left in the outbox), then
    ``changes`` written to its row as a lost worker or a bad request would leave it."""
    with write_session(db) as session:
        analysis = submit_durability(session, study=session.get_one(models.Study, study_id),
                                     run=None, request=DurabilityRequest())
        for name, value in changes.items():
            setattr(analysis, name, value)
        return analysis.id


def _get(db: Settings, analysis_id: uuid.UUID) -> models.DurabilityAnalysis:
    with session_factory(db)() as session:
        return session.get_one(models.DurabilityAnalysis, analysis_id)


LOST = {"state": "running", "lease": "dead-worker", "worker": "gone:1/MainThread",
        "attempts": 1}


def test_duplicate_stale_and_redelivered_messages(db: Settings, submit: Submit) -> None:
    study_id = _finished_study(db, submit)
    done = _analysis(db, study_id)
    assert execute_durability(db, done, attempt=1) == "succeeded"
    assert count(db, models.DurabilityDamage, analysis_id=done) == ROWS
    assert count(db, models.DurabilityKv, analysis_id=done) == 4
    assert execute_durability(db, done, attempt=1) == "skipped: analysis is succeeded"
    assert count(db, models.DurabilityDamage, analysis_id=done) == ROWS
    assert _get(db, done).attempts == 1 and _get(db, done).lease is None

    # its worker died holding the lease: the reaper queues attempt 2, the old message is stale
    stale = _analysis(db, study_id, **LOST, heartbeat_at=utcnow() - timedelta(hours=1))
    assert reap_stale_jobs(db).reaped == 1
    row = _get(db, stale)
    assert (row.state, row.attempts, row.generation) == ("queued", 2, 2)
    assert "silent" in row.error
    assert execute_durability(db, stale, attempt=1).startswith("skipped: stale message")
    assert execute_durability(db, stale, attempt=2) == "succeeded"
    assert _get(db, stale).attempts == 2
    assert count(db, models.DurabilityDamage, analysis_id=stale) == ROWS

    # delivered again while the lease is held: a copy while its holder beats is skipped;
    # once the holder is lost, a new attempt, or failed_resource past max_attempts (the
    # policy of every leased job)
    beating = _analysis(db, study_id, **LOST, heartbeat_at=utcnow())
    assert execute_durability(db, beating, attempt=1) == (
        "skipped: analysis is being computed by gone:1/MainThread")
    assert _get(db, beating).attempts == 1
    silent = utcnow() - timedelta(seconds=db.heartbeat_timeout_s + 1)
    again = _analysis(db, study_id, **LOST, heartbeat_at=silent)
    assert execute_durability(db, again, attempt=1) == "succeeded"
    assert _get(db, again).attempts == 2
    spent = _analysis(db, study_id, **{**LOST, "attempts": db.max_attempts},
                      heartbeat_at=silent)
    assert execute_durability(db, spent, attempt=1) == "failed_resource"
    row = _get(db, spent)
    assert row.state == "failed_resource"
    assert row.error == (f"delivered again after its worker gone:1/MainThread was lost; "
                         f"{db.max_attempts} attempts started, max_attempts={db.max_attempts} "
                         "(killed or out of memory?)")
    assert count(db, models.DurabilityDamage, analysis_id=spent) == 0


def test_a_restarted_pool_resumes_and_bad_input_fails_located(db: Settings,
                                                              submit: Submit) -> None:
    study_id = _finished_study(db, submit)
    left = _analysis(db, study_id, **LOST, heartbeat_at=utcnow())
    with write_session(db) as session:  # its message went out with the pool that died
        for message in session.query(models.OutboxMessage).filter_by(
                task="hypodyn.durability"):
            message.dispatched_at = utcnow()
    bad = _analysis(db, study_id)
    with write_session(db) as session:  # a request the library rejects (checked at the job)
        analysis = lock_analysis(session, bad)
        assert analysis is not None
        analysis.spec = {**analysis.spec,
                         "stress_factors": {"pinion": {"drive": {"bending": -1.0}}}}
    start_embedded_pool(db)
    try:
        for analysis_id in (left, bad):
            deadline = time.monotonic() + 60
            while _get(db, analysis_id).state not in TERMINAL_ANALYSIS_STATES:
                assert time.monotonic() < deadline
                time.sleep(0.05)
        row = _get(db, left)
        assert (row.state, row.attempts) == ("succeeded", 2), row.error
        failed = _get(db, bad)
        assert failed.state == "failed"
        assert "stress_factors.pinion.drive" in failed.error and "bending" in failed.error
    finally:
        stop_embedded_pool()
