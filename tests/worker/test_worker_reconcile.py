"""The database reconciles with the broker (docs/reliability.md §2.4): a job whose message was
lost is sent again, cancel and resubmit work whatever the broker holds, a dead process of this
host loses its leases at once, a copy of a message whose holder beats is skipped, and a
database outage never costs an attempt."""

from __future__ import annotations

import socket
import subprocess
import threading
import time
import uuid
from datetime import timedelta

import psycopg
import pytest
from sqlalchemy import select, update
from sqlalchemy.exc import OperationalError

from service.db import models
from service.db.models import utcnow
from service.db.session import engine_for, session_factory, write_session
from service.lifecycle import cancel_study, resubmit_failed
from service.settings import Settings
from service.studies import submit_study
from service.study_spec import StudySpec
from tests.kit.databases import PG_SERVER, add_design, count, runs_of
from tests.kit.studies import Submit, nltv_spec
from tests.kit.waits import assert_exactly_once, wait_for_study
from worker import chunk as jobs
from worker import reaper
from worker.embedded import start_embedded_pool
from worker.heartbeat import worker_id
from worker.reaper import reap, reap_stale_jobs

pytestmark = pytest.mark.integration


def _submit_lost(settings: Settings, spec: dict[str, object]) -> uuid.UUID:
    """A study whose messages were handed to the broker a minute ago and lost there: its
    outbox rows are dispatched in the transaction that wrote them, so nobody sends them."""
    project_id, design_id = add_design(settings)
    with write_session(settings) as session:
        design = session.get_one(models.Design, design_id)
        study = submit_study(session, project_id=project_id, design=design,
                             spec=StudySpec.model_validate(spec),
                             chunk_points=settings.sweep_chunk_points)
        session.flush()
        session.execute(update(models.OutboxMessage).values(
            dispatched_at=utcnow() - timedelta(minutes=1)))
        return study.id


def _between_chunks(settings: Settings, submit: Submit) -> tuple[uuid.UUID, uuid.UUID]:
    """A one-run study whose chunk 0 of 2 committed and whose chunk-1 message was lost."""
    study_id = submit(settings, nltv_spec(n_runs=1, n=4), dispatch=False)
    (run,) = runs_of(settings, study_id)
    assert jobs.execute_chunk(settings, run.id, 0, attempt=1) == "done"
    with write_session(settings) as session:
        session.execute(update(models.OutboxMessage).values(
            dispatched_at=utcnow() - timedelta(minutes=1)))
    return study_id, run.id


def test_runs_whose_messages_the_broker_lost_are_sent_again(db: Settings) -> None:
    settings = db.model_copy(update={"lost_message_grace_s": 1.0})
    start_embedded_pool(settings)
    study_id = _submit_lost(settings, nltv_spec(n_runs=2, n=4))
    assert wait_for_study(settings, study_id, timeout=60) == "completed"
    runs = runs_of(settings, study_id)
    # sent again at generation 2 (copies of generation 1 are stale), and no attempt counted
    assert {(r.generation, r.attempts) for r in runs} == {(2, 1)}
    assert_exactly_once(settings, study_id, points_per_run=4)
    with session_factory(settings)() as session:
        unacked = session.scalars(select(models.OutboxMessage.task_id).where(
            models.OutboxMessage.acked_at.is_(None))).all()
    # every message a worker received was acknowledged; only the two lost ones never were
    assert sorted(unacked) == sorted(f"{r.id}:0:1" for r in runs)


def test_cancel_ends_a_run_whose_next_message_was_lost(db: Settings, submit: Submit) -> None:
    study_id, run_id = _between_chunks(db, submit)
    with write_session(db) as session:
        cancel_study(session, session.get_one(models.Study, study_id))
    with session_factory(db)() as session:
        run = session.get_one(models.Run, run_id)
        study = session.get_one(models.Study, study_id)
        assert (run.state, run.chunks_done, study.state) == ("cancelled", 1, "cancelled")
    assert jobs.execute_chunk(db, run_id, 1, attempt=1) == "skipped: run is cancelled"


def test_resubmit_sends_a_stuck_run_again(db: Settings, submit: Submit) -> None:
    study_id, run_id = _between_chunks(db, submit)
    with write_session(db) as session:
        assert resubmit_failed(session, session.get_one(models.Study, study_id)) == 1
    with session_factory(db)() as session:
        run = session.get_one(models.Run, run_id)
        assert (run.state, run.generation, run.attempts) == ("running", 2, 1)
        assert session.scalars(select(models.OutboxMessage.task_id).where(
            models.OutboxMessage.dispatched_at.is_(None))).all() == [f"{run_id}:1:2"]
    start_embedded_pool(db)
    assert wait_for_study(db, study_id) == "completed"
    assert_exactly_once(db, study_id, points_per_run=4)


def _dead_pid() -> int:
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid


def test_a_lease_of_a_dead_process_of_this_host_is_requeued_at_once(db: Settings,
                                                                    submit: Submit) -> None:
    study_id = submit(db, nltv_spec(n_runs=2, n=2), dispatch=False)
    dead, alive = runs_of(db, study_id)
    gone = f"{socket.gethostname()}:{_dead_pid()}/MainThread"
    with write_session(db) as session:  # both beat a moment ago
        for run_id, worker in ((dead.id, gone), (alive.id, worker_id())):
            run = session.get_one(models.Run, run_id)
            run.lease, run.worker, run.state, run.attempts = "held", worker, "running", 1
            run.heartbeat_at = utcnow()
    outcome = reap_stale_jobs(db)
    assert outcome.requeued == [dead.id]
    with session_factory(db)() as session:
        dead_after = session.get_one(models.Run, dead.id)
        alive_after = session.get_one(models.Run, alive.id)
    assert (dead_after.attempts, dead_after.generation, dead_after.lease) == (2, 2, None)
    assert dead_after.error == f"worker {gone} is gone in chunk 0"
    assert (alive_after.attempts, alive_after.lease) == (1, "held")


def test_a_copy_of_a_message_is_skipped_while_its_holder_beats_and_a_retry_takes_over(
        db: Settings, submit: Submit) -> None:
    study_id = submit(db, nltv_spec(n_runs=1, n=2), dispatch=False)
    (run,) = runs_of(db, study_id)
    with write_session(db) as session:
        outcome, claim = jobs._claim(session, db, run.id, 0, 1)
    assert outcome == "claimed" and claim is not None
    # delivered twice (or again after the visibility timeout) while its holder computes
    assert jobs.execute_chunk(db, run.id, 0, attempt=1) == (
        f"skipped: chunk 0 is being computed by {worker_id()}")
    # the same message retried after a database outage: its own earlier execution held it
    assert jobs.execute_chunk(db, run.id, 0, attempt=1, retry=True) == "succeeded"
    (after,) = runs_of(db, study_id)
    assert (after.attempts, after.generation) == (1, 1)
    assert_exactly_once(db, study_id, points_per_run=2)


def _database_name(settings: Settings) -> str:
    return settings.database.rsplit("/", 1)[1]


def _cut_when_leased(settings: Settings, run_id: uuid.UUID, cut: threading.Event) -> None:
    """Take the database away (no new connections, every session ended) as soon as the run
    is claimed, while its chunk computes."""
    name = _database_name(settings)
    with psycopg.connect(f"{PG_SERVER}/{name}", autocommit=True) as conn:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            row = conn.execute("SELECT lease FROM runs WHERE id = %s", (run_id,)).fetchone()
            if row is not None and row[0] is not None:
                break
            time.sleep(0.01)
    with psycopg.connect(f"{PG_SERVER}/postgres", autocommit=True) as admin:
        admin.execute(f'ALTER DATABASE "{name}" ALLOW_CONNECTIONS false')
        admin.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                      "WHERE datname = %s", (name,))
    cut.set()


def _restore(settings: Settings) -> None:
    with psycopg.connect(f"{PG_SERVER}/postgres", autocommit=True) as admin:
        admin.execute(f'ALTER DATABASE "{_database_name(settings)}" ALLOW_CONNECTIONS true')


def test_database_outages_during_a_chunk_never_count_as_attempts(pg_db: Settings,
                                                                 submit: Submit) -> None:
    settings = pg_db.model_copy(update={"sweep_chunk_points": 6})
    study_id = submit(settings, nltv_spec(n_runs=1, n=6), dispatch=False)
    (run,) = runs_of(settings, study_id)
    try:
        for blip in range(3):  # three outages, each while the chunk computes
            cut = threading.Event()
            cutter = threading.Thread(target=_cut_when_leased, args=(settings, run.id, cut))
            cutter.start()
            with pytest.raises(OperationalError):
                jobs.execute_chunk(settings, run.id, 0, attempt=1, retry=blip > 0)
            cutter.join(timeout=60)
            assert cut.is_set()
            _restore(settings)
            engine_for(settings).dispose()
    finally:
        _restore(settings)
    assert jobs.execute_chunk(settings, run.id, 0, attempt=1, retry=True) == "succeeded"
    (after,) = runs_of(settings, study_id)
    assert (after.state, after.attempts, after.generation) == ("succeeded", 1, 1)
    assert_exactly_once(settings, study_id, points_per_run=6)


def test_after_a_database_outage_the_reaper_waits_a_heartbeat_timeout(
        pg_db: Settings, submit: Submit, monkeypatch: pytest.MonkeyPatch) -> None:
    # this process's memory of outages, for this test only (the grace would outlive it)
    monkeypatch.setattr(reaper, "_outage", reaper._OutageClock())
    settings = pg_db.model_copy(update={"heartbeat_timeout_s": 1.0})
    study_id = submit(settings, nltv_spec(n_runs=1, n=2), dispatch=False)
    (run,) = runs_of(settings, study_id)
    with write_session(settings) as session:  # its holder could not beat during the outage
        job = session.get_one(models.Run, run.id)
        job.lease, job.worker, job.state, job.attempts = "held", "elsewhere:1/T", "running", 1
        job.heartbeat_at = utcnow() - timedelta(seconds=5)
    name = _database_name(settings)
    try:
        with psycopg.connect(f"{PG_SERVER}/postgres", autocommit=True) as admin:
            admin.execute(f'ALTER DATABASE "{name}" ALLOW_CONNECTIONS false')
            admin.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                          "WHERE datname = %s", (name,))
        reap(settings)  # a pass that meets the outage (logged, not raised)
    finally:
        _restore(settings)
    assert reap_stale_jobs(settings).requeued == []  # back: the holders get time to beat
    time.sleep(1.1)
    assert reap_stale_jobs(settings).requeued == [run.id]


def test_dispatched_outbox_rows_are_pruned_after_their_retention(db: Settings,
                                                                 submit: Submit) -> None:
    start_embedded_pool(db)
    study_id = submit(db, nltv_spec(n_runs=2, n=2))
    assert wait_for_study(db, study_id) == "completed"
    assert count(db, models.OutboxMessage) == 2
    assert reap_stale_jobs(db).pruned == 0
    assert reap_stale_jobs(db.model_copy(update={"outbox_retention_s": 1e-3})).pruned == 2
    assert count(db, models.OutboxMessage) == 0


def test_a_lost_holder_of_a_cancelled_study_ends_cancelled(db: Settings, submit: Submit) -> None:
    study_id = submit(db, nltv_spec(n_runs=1, n=2), dispatch=False)
    (run,) = runs_of(db, study_id)
    with write_session(db) as session:  # claimed by a worker that then died
        job = session.get_one(models.Run, run.id)
        job.lease, job.worker, job.state, job.attempts = "held", "elsewhere:1/T", "running", 1
        job.heartbeat_at = utcnow() - timedelta(seconds=db.heartbeat_timeout_s + 1)
    with write_session(db) as session:
        cancel_study(session, session.get_one(models.Study, study_id))
    assert [r.state for r in runs_of(db, study_id)] == ["running"]  # held: stops at its commit
    assert reap_stale_jobs(db).requeued == [run.id]
    with session_factory(db)() as session:
        assert session.get_one(models.Study, study_id).state == "cancelled"
    assert [(r.state, r.attempts) for r in runs_of(db, study_id)] == [("cancelled", 1)]
    assert count(db, models.OutboxMessage) == 1  # no message for a cancelled run
