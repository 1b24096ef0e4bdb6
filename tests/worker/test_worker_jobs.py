"""Run jobs through the embedded pool on SQLite and PostgreSQL: every point exactly once,
checkpointed continuation, modes and LTI runs, cancellation, resubmission, redelivery after a
lost worker, stale and duplicate messages."""

from __future__ import annotations

import time
import uuid
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import select

from service.db import models
from service.db.models import utcnow
from service.db.session import session_factory, write_session
from service.design_paths import with_parameters
from service.lifecycle import cancel_study, resubmit_failed, study_progress
from service.outbox import dispatch_pending
from service.settings import Settings
from service.studies import submit_study
from service.study_spec import StudySpec
from solver.linear import frequency_response, modes
from solver.mesh_params import constant_mesh
from solver.mesh_source import nltv_system, resolve_mesh
from solver.model import build_model
from solver.nltv.sweep import sweep
from solver.nltv.system import NltvOptions
from solver.reference import reference_design
from tests.kit.databases import count, ltca_dataset, runs_of
from tests.kit.studies import Submit, nltv_spec
from tests.kit.waits import assert_exactly_once, wait_for_study
from worker import chunk as jobs
from worker.compute import compute_chunk
from worker.embedded import start_embedded_pool
from worker.heartbeat import worker_id

pytestmark = pytest.mark.integration


def test_nltv_study_stores_every_point_exactly_once(db: Settings, submit: Submit) -> None:
    start_embedded_pool(db)
    study_id = submit(db, nltv_spec(n_runs=8, n=4))
    assert wait_for_study(db, study_id) == "completed"
    assert_exactly_once(db, study_id, points_per_run=4)
    runs = runs_of(db, study_id)
    assert {r.attempts for r in runs} == {1}
    assert all(r.summary and r.summary["points"] == 4 and r.summary["tooth_histories"] > 0
               for r in runs)
    with session_factory(db)() as session:
        study = session.get_one(models.Study, study_id)
        progress = study_progress(session, study)
        assert study.finished is not None
        undispatched = session.scalars(select(models.OutboxMessage).where(
            models.OutboxMessage.dispatched_at.is_(None))).all()
    assert progress["succeeded"] == 8 and progress["points_done"] == progress["points_total"]
    assert undispatched == []
    assert count(db, models.OutboxMessage) == 8 * 2  # one message per chunk


def test_chunked_continuation_equals_one_uninterrupted_sweep(sqlite_db: Settings,
                                                             submit: Submit) -> None:
    """The checkpoint (final state as a JSON list) continues a sweep exactly."""
    body = nltv_spec(n_runs=1, n=5, mode="continuation", direction="both", mesh="constant")
    body["space"] = {}
    start_embedded_pool(sqlite_db)
    study_id = submit(sqlite_db, body)
    assert wait_for_study(sqlite_db, study_id) == "completed"
    spec = StudySpec.model_validate(body)
    assert spec.analysis.sweep is not None
    design = reference_design()
    system = nltv_system(design, resolve_mesh(design, "constant"))
    direct = sweep(system, spec.analysis.sweep.frequencies(), mode="continuation",
                   direction="both", options=NltvOptions(record_cycles=8), workers=1)
    with session_factory(sqlite_db)() as session:
        rows = session.execute(select(models.RunPoint.direction, models.RunPoint.point_index,
                                      models.RunPoint.dte_rms)).all()
    stored = {(d, i): v for d, i, v in rows}
    assert len(stored) == 10
    for direction, rms in direct.dte_rms.items():
        got = [stored[(direction, i)] for i in range(5)]
        np.testing.assert_allclose(got, rms, rtol=1e-12, atol=0)


def test_modes_and_lti_runs_store_their_results(sqlite_db: Settings, submit: Submit) -> None:
    start_embedded_pool(sqlite_db)
    modes_id = submit(sqlite_db, {"mesh": {"kind": "constant"}, "analysis": {"kind": "modes"}})
    lti_id = submit(sqlite_db, {"mesh": {"kind": "constant"}, "analysis": {
        "kind": "lti", "sweep": {"start_hz": 100, "stop_hz": 4000, "n": 9}}})
    assert wait_for_study(sqlite_db, modes_id) == wait_for_study(sqlite_db, lti_id) == "completed"
    design = reference_design()
    model = build_model(design, constant_mesh(design))
    (run,) = runs_of(sqlite_db, modes_id)
    assert run.summary is not None
    np.testing.assert_allclose(run.summary["natural_frequencies_hz"],
                               modes(model).natural_frequencies_hz, rtol=1e-12)
    (lti,) = runs_of(sqlite_db, lti_id)
    assert lti.summary is not None and lti.points_done == 9
    fr = frequency_response(model, np.linspace(100, 4000, 9))
    with session_factory(sqlite_db)() as session:
        points = session.scalars(select(models.RunPoint).where(models.RunPoint.run_id == lti.id)
                                 .order_by(models.RunPoint.point_index)).all()
    assert [p.direction for p in points] == ["lti"] * 9
    np.testing.assert_allclose([p.angular_dte_peak_to_peak for p in points],
                               2 * np.abs(fr.angular_dte), rtol=1e-12)


def test_cancel_before_start_cancels_every_queued_run(db: Settings, submit: Submit) -> None:
    study_id = submit(db, nltv_spec(n_runs=3, n=2), dispatch=False)
    with write_session(db) as session:
        cancel_study(session, session.get_one(models.Study, study_id))
    start_embedded_pool(db)  # the messages are delivered, and skipped
    assert wait_for_study(db, study_id) == "cancelled"
    time.sleep(0.3)
    assert [r.state for r in runs_of(db, study_id)] == ["cancelled"] * 3
    assert count(db, models.RunPoint) == 0


def test_cancel_stops_running_runs_between_chunks(db: Settings, submit: Submit) -> None:
    start_embedded_pool(db)
    study_id = submit(db, nltv_spec(n_runs=8, n=12))
    deadline = time.monotonic() + 30
    while not any(r.chunks_done for r in runs_of(db, study_id)):
        assert time.monotonic() < deadline
        time.sleep(0.02)
    with write_session(db) as session:
        cancel_study(session, session.get_one(models.Study, study_id))
    assert wait_for_study(db, study_id) == "cancelled"
    runs = runs_of(db, study_id)
    assert {r.state for r in runs} <= {"cancelled", "succeeded"}
    assert any(r.state == "cancelled" and 0 < r.chunks_done < r.chunks_total for r in runs)
    for r in runs:  # what was computed is stored, once
        assert count(db, models.RunPoint, run_id=r.id) == r.points_done


def test_failed_runs_record_the_solver_error_and_can_be_resubmitted(
        db: Settings, submit: Submit) -> None:
    body = nltv_spec(n_runs=1, n=2)
    body["space"] = {"kind": "list", "parameters": {"geometry.hypoid_offset": [0.023, 0.03]}}
    study_id = submit(db, body, dispatch=False)
    start_embedded_pool(db)
    assert wait_for_study(db, study_id) == "failed"
    ok, bad = runs_of(db, study_id)
    assert ok.state == "succeeded"
    assert bad.state == "failed" and bad.error == (
        "chunk 0: SolverInputError: geometry.hypoid_offset = 0.03 m disagrees with the frames: "
        "the pinion and gear axes of frames.pinion / frames.gear are 0.022823 m apart")
    with write_session(db) as session:
        study = session.get_one(models.Study, study_id)
        assert resubmit_failed(session, study) == 1
        assert study.state == "running"
    (again,) = [r for r in runs_of(db, study_id) if r.index == 1]
    assert again.state in ("queued", "running", "failed")
    dispatch_pending(db)
    assert wait_for_study(db, study_id) == "failed"  # the same input fails the same way


def test_resubmitted_runs_resume_and_complete_the_study(db: Settings, submit: Submit) -> None:
    study_id = submit(db, nltv_spec(n_runs=2, n=4), dispatch=False)
    with write_session(db) as session:  # as if run 1 had failed
        run = session.scalars(select(models.Run).where(models.Run.study_id == study_id,
                                                       models.Run.index == 1)).one()
        run.state, run.error, run.attempts = "failed_resource", "lost", 3
    start_embedded_pool(db)
    assert wait_for_study(db, study_id) == "failed"
    with write_session(db) as session:
        assert resubmit_failed(session, session.get_one(models.Study, study_id)) == 1
        run = session.get_one(models.Run, run.id)
        assert (run.state, run.attempts, run.error) == ("queued", 0, "")
    dispatch_pending(db)
    assert wait_for_study(db, study_id) == "completed"
    assert_exactly_once(db, study_id, points_per_run=4)


def _as_if_claimed_by_a_dead_worker(settings: Settings, run_id: uuid.UUID,
                                    attempts: int) -> None:
    """A lease of a worker of another host that stopped beating a heartbeat timeout ago."""
    with write_session(settings) as session:
        run = session.get_one(models.Run, run_id)
        run.lease, run.worker = "dead", "gone:1/MainThread"
        run.state, run.attempts = "running", attempts
        run.heartbeat_at = run.started_at = (
            utcnow() - timedelta(seconds=settings.heartbeat_timeout_s + 1))


def test_redelivery_of_a_leased_chunk_is_a_new_attempt_then_failed_resource(
        db: Settings, submit: Submit) -> None:
    study_id = submit(db, nltv_spec(n_runs=2, n=2), dispatch=False)
    first, second = runs_of(db, study_id)
    _as_if_claimed_by_a_dead_worker(db, first.id, attempts=1)
    assert jobs.execute_chunk(db, first.id, 0, attempt=1) == "succeeded"
    (first,) = [r for r in runs_of(db, study_id) if r.index == 0]
    assert (first.attempts, first.generation, first.error, first.lease) == (2, 2, "", None)

    _as_if_claimed_by_a_dead_worker(db, second.id, attempts=db.max_attempts)
    assert jobs.execute_chunk(db, second.id, 0, attempt=1) == "failed_resource"
    (second,) = [r for r in runs_of(db, study_id) if r.index == 1]
    assert second.attempts == db.max_attempts
    assert second.error == (
        "chunk 0 delivered again after its worker gone:1/MainThread was lost; 3 attempts "
        "started, max_attempts=3 (killed or out of memory?)")
    assert wait_for_study(db, study_id, timeout=1) == "failed"
    assert count(db, models.RunPoint, run_id=second.id) == 0


def test_duplicate_stale_and_late_messages_change_nothing(db: Settings, submit: Submit) -> None:
    study_id = submit(db, nltv_spec(n_runs=1, n=4), dispatch=False)
    (run,) = runs_of(db, study_id)
    assert jobs.execute_chunk(db, run.id, 1, attempt=1).startswith("skipped: chunk 1 is ahead")
    assert jobs.execute_chunk(db, run.id, 0, attempt=1) == "done"
    assert jobs.execute_chunk(db, run.id, 0, attempt=1) == "skipped: chunk 0 is done"
    with write_session(db) as session:  # a requeue happened meanwhile: generation 2
        session.get_one(models.Run, run.id).generation = 2
    assert jobs.execute_chunk(db, run.id, 1, attempt=1) == "skipped: stale message (attempt 1 < 2)"
    assert jobs.execute_chunk(db, run.id, 1, attempt=2) == "succeeded"
    assert jobs.execute_chunk(db, run.id, 1, attempt=2) == "skipped: run is succeeded"
    assert_exactly_once(db, study_id, points_per_run=4)


def test_a_chunk_whose_lease_was_taken_over_is_discarded(db: Settings, submit: Submit) -> None:
    study_id = submit(db, nltv_spec(n_runs=1, n=2), dispatch=False)
    (run,) = runs_of(db, study_id)
    with write_session(db) as session:
        outcome, slow = jobs._claim(session, db, run.id, 0, 1)
    assert outcome == "claimed" and slow is not None
    # while the holder beats, a copy of its message is a duplicate and skipped
    assert jobs.execute_chunk(db, run.id, 0, attempt=1) == (
        f"skipped: chunk 0 is being computed by {worker_id()}")
    # the slow holder looks dead: the chunk is delivered again and completed by another worker
    with write_session(db) as session:
        session.get_one(models.Run, run.id).heartbeat_at = (
            utcnow() - timedelta(seconds=db.heartbeat_timeout_s + 1))
    assert jobs.execute_chunk(db, run.id, 0, attempt=1) == "succeeded"
    result = compute_chunk(slow.job)
    with write_session(db) as session:
        assert jobs._commit_chunk(session, slow, result) == "skipped: lease lost"
    assert_exactly_once(db, study_id, points_per_run=2)


def test_unknown_or_deleted_runs_are_skipped(sqlite_db: Settings) -> None:
    assert jobs.execute_chunk(sqlite_db, uuid.uuid4(), 0) == "skipped: no such run"


def test_an_uploaded_ltca_dataset_is_the_mesh_of_every_run(db: Settings) -> None:
    project_id, design_id, dataset_id = ltca_dataset(db)
    body = nltv_spec(n_runs=2, n=3)
    body["mesh"] = {"kind": "ltca", "ltca_dataset_id": str(dataset_id)}
    body["space"]["parameters"].pop("operating.pinion_torque")  # one load case, at 300 N·m
    with write_session(db) as session:
        study_id = submit_study(session, project_id=project_id,
                                design=session.get_one(models.Design, design_id),
                                spec=StudySpec.model_validate(body), chunk_points=2).id
    start_embedded_pool(db)
    assert wait_for_study(db, study_id) == "completed"
    assert_exactly_once(db, study_id, points_per_run=3)
    run = runs_of(db, study_id)[0]
    assert run.summary is not None
    assert run.summary["source"] == f"multi-point from LTCA dataset {dataset_id}"
    # the same mesh as the built-in LTCA at the same torque
    builtin = StudySpec.model_validate({**body, "mesh": {"kind": "builtin", "torque": 300.0}})
    design = with_parameters(reference_design(), run.parameters)
    system = nltv_system(design, resolve_mesh(design, "builtin", torque=300.0))
    assert builtin.analysis.sweep is not None
    direct = sweep(system, builtin.analysis.sweep.frequencies(), mode="independent",
                   options=NltvOptions(record_cycles=8), workers=1)
    with session_factory(db)() as session:
        stored = session.scalars(select(models.RunPoint.dte_rms).where(
            models.RunPoint.run_id == run.id).order_by(models.RunPoint.point_index)).all()
    np.testing.assert_allclose(stored, direct.dte_rms["independent"], rtol=1e-9)
