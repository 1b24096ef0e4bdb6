"""Run reuse by content key (service.reuse) through the real embedded pool on SQLite and
PostgreSQL: an identical study resubmitted is a copy (fast, equal points, copied blobs), reuse
stays inside a project, ``"reuse": false`` recomputes, twins in flight are computed once, a
failed or cancelled original releases its twin, deleting the source keeps the copies."""

from __future__ import annotations

import time
import uuid
from datetime import timedelta
from typing import Any

import numpy as np
import pytest
from sqlalchemy import delete, select

from service import retention, reuse
from service.db import models
from service.db.arrays import load_array
from service.db.models import utcnow
from service.db.session import session_factory, write_session
from service.lifecycle import RunState, cancel_study, end_run, lock_run_and_study
from service.outbox import chunk_task_id, dispatch_pending
from service.reuse import REUSE_PENDING
from service.settings import Settings
from service.studies import submit_study
from service.study_spec import StudySpec
from tests.kit.databases import add_design, runs_of
from tests.kit.studies import nltv_spec
from tests.kit.waits import assert_exactly_once, wait_for_study
from worker.embedded import start_embedded_pool
from worker.reaper import _waiting_jobs

pytestmark = pytest.mark.integration

#: 2 runs x 8 points, continuation both ways (16 points a run): ~2 s to compute, ~0.05 s to copy.
SPEC = nltv_spec(n_runs=2, n=8, mode="continuation", direction="both", record_cycles=32)
KPI_COLUMNS = [c.key for c in models.RunKpi.__table__.columns
               if c.key not in ("id", "run_id", "study_id", "created")]
POINT_COLUMNS = [c.key for c in models.RunPoint.__table__.columns
                 if c.key not in ("id", "run_id", "created")]


def _submit(settings: Settings, project: tuple[uuid.UUID, uuid.UUID], spec: dict[str, Any],
            dispatch: bool = True) -> uuid.UUID:
    project_id, design_id = project
    with write_session(settings) as session:
        design = session.get_one(models.Design, design_id)
        study = submit_study(session, project_id=project_id, design=design,
                             spec=StudySpec.model_validate(spec),
                             chunk_points=settings.sweep_chunk_points)
        study_id = study.id
    if dispatch:
        dispatch_pending(settings)
    return study_id


def _points(settings: Settings, run_id: uuid.UUID) -> list[tuple[Any, ...]]:
    with session_factory(settings)() as session:
        rows = session.scalars(select(models.RunPoint).where(models.RunPoint.run_id == run_id)
                               .order_by(models.RunPoint.direction,
                                         models.RunPoint.point_index)).all()
        return [tuple(getattr(r, c) for c in POINT_COLUMNS) for r in rows]


def _histories(settings: Settings, run_id: uuid.UUID) -> list[tuple[Any, ...]]:
    with session_factory(settings)() as session:
        rows = session.execute(select(models.ToothHistory, models.ArrayBlob).join(
            models.ArrayBlob, models.ArrayBlob.id == models.ToothHistory.blob_id).where(
            models.ToothHistory.run_id == run_id).order_by(
            models.ToothHistory.direction, models.ToothHistory.point_index,
            models.ToothHistory.pair)).all()
        return [(h.direction, h.point_index, h.pair, b.id, load_array(b)) for h, b in rows]


def _assert_copy(settings: Settings, source: models.Run, copy: models.Run) -> None:
    assert copy.state == "succeeded" and copy.reused_from == source.id
    assert copy.content_key == source.content_key and copy.attempts == 0
    assert (copy.points_done, copy.chunks_done) == (source.points_done, source.chunks_done)
    assert copy.summary == source.summary
    points = _points(settings, source.id)
    assert points and _points(settings, copy.id) == points
    with session_factory(settings)() as session:
        kpis = {r.run_id: {c: getattr(r, c) for c in KPI_COLUMNS} for r in session.scalars(
            select(models.RunKpi).where(models.RunKpi.run_id.in_([source.id, copy.id])))}
    assert kpis[copy.id] == kpis[source.id]
    ours, theirs = _histories(settings, copy.id), _histories(settings, source.id)
    assert len(ours) == len(theirs) > 0
    for a, b in zip(ours, theirs, strict=True):
        assert a[:3] == b[:3] and a[3] != b[3]  # same history, its own blob
        np.testing.assert_array_equal(a[4], b[4])


def test_identical_study_resubmitted_is_a_fast_exact_copy(db: Settings) -> None:
    start_embedded_pool(db)
    project = add_design(db)
    started = time.perf_counter()
    first = _submit(db, project, SPEC)
    assert wait_for_study(db, first, timeout=180) == "completed"
    computed_s = time.perf_counter() - started
    started = time.perf_counter()
    again = _submit(db, project, SPEC)
    assert wait_for_study(db, again, timeout=30) == "completed"
    reused_s = time.perf_counter() - started
    print(f"computed {computed_s:.3f} s, reused {reused_s:.3f} s")
    assert reused_s * 10 <= computed_s, (reused_s, computed_s)
    assert_exactly_once(db, again, points_per_run=16)
    for source, copy in zip(runs_of(db, first), runs_of(db, again), strict=True):
        assert source.reused_from is None and len(source.content_key or "") == 64
        _assert_copy(db, source, copy)
    with session_factory(db)() as session:  # nothing was sent for the copies
        sent = session.scalars(select(models.OutboxMessage.task_id)).all()
    assert not any(str(r.id) in task for r in runs_of(db, again) for task in sent)


def test_reuse_false_recomputes_and_reuse_never_crosses_projects(db: Settings) -> None:
    start_embedded_pool(db)
    spec = nltv_spec(n_runs=1, n=2)
    project = add_design(db)
    first = _submit(db, project, spec)
    assert wait_for_study(db, first) == "completed"
    forced = _submit(db, project, {**spec, "reuse": False})
    elsewhere = _submit(db, add_design(db), spec)  # another project, same design and spec
    for study in (forced, elsewhere):
        assert wait_for_study(db, study) == "completed"
        (run,) = runs_of(db, study)
        assert run.reused_from is None and run.attempts == 1
        assert run.content_key == runs_of(db, first)[0].content_key
    (source,) = runs_of(db, first)
    (recomputed,) = runs_of(db, forced)
    assert _points(db, recomputed.id) == _points(db, source.id)  # deterministic solver


def test_a_new_solver_version_recomputes(db: Settings, monkeypatch: pytest.MonkeyPatch) -> None:
    start_embedded_pool(db)
    spec = nltv_spec(n_runs=1, n=2)
    project = add_design(db)
    first = _submit(db, project, spec)
    assert wait_for_study(db, first) == "completed"
    monkeypatch.setattr(reuse, "solver_version", lambda: "999.0")  # as after an upgrade
    upgraded = _submit(db, project, spec)
    assert wait_for_study(db, upgraded) == "completed"
    (old,), (new,) = runs_of(db, first), runs_of(db, upgraded)
    assert new.content_key != old.content_key and new.reused_from is None and new.attempts == 1
    again = _submit(db, project, spec)  # the same version again: reused from the new run
    assert wait_for_study(db, again) == "completed"
    assert runs_of(db, again)[0].reused_from == new.id


def test_twins_in_flight_are_computed_once(db: Settings) -> None:
    spec = nltv_spec(n_runs=2, n=2)
    project = add_design(db)
    first = _submit(db, project, spec, dispatch=False)  # queued, no worker yet
    twin = _submit(db, project, spec, dispatch=False)
    # a third in the same study: two runs with one key (the same variant twice)
    doubled = _submit(db, project, {**spec, "space": {"kind": "list", "parameters": {
        "damping.mesh_ratio": [0.03, 0.03], "operating.pinion_torque": [200.0, 200.0]}}},
        dispatch=False)
    waiting = runs_of(db, twin)
    assert all((r.checkpoint or {}).get(REUSE_PENDING) and r.state == "queued"
               for r in waiting)
    assert [r.reused_from for r in waiting] == [r.id for r in runs_of(db, first)]
    d0, d1 = runs_of(db, doubled)
    assert d0.reused_from == runs_of(db, first)[0].id and d1.reused_from == d0.reused_from
    start_embedded_pool(db)
    dispatch_pending(db)
    for study in (first, twin, doubled):
        assert wait_for_study(db, study) == "completed"
    for source, copy in zip(runs_of(db, first), runs_of(db, twin), strict=True):
        assert source.attempts == 1
        _assert_copy(db, source, copy)
        assert REUSE_PENDING not in (copy.checkpoint or {})
    with session_factory(db)() as session:  # one message per chunk of the first study only
        sent = session.scalars(select(models.OutboxMessage.task_id)).all()
    assert sorted(sent) == sorted(chunk_task_id(r.id, 0, 1) for r in runs_of(db, first)), sent


def test_the_reaper_never_takes_a_waiting_twin_for_a_lost_message(db: Settings) -> None:
    spec = nltv_spec(n_runs=1, n=2)
    project = add_design(db)
    first = _submit(db, project, spec, dispatch=False)
    twin = _submit(db, project, spec, dispatch=False)
    with write_session(db) as session:  # the original's message lost too: it is found
        session.execute(delete(models.OutboxMessage))
    later = utcnow() + timedelta(hours=1)
    with session_factory(db)() as session:
        found = {job.job_id for job in _waiting_jobs(session, later, grace_s=5.0)}
    assert found == {runs_of(db, first)[0].id}
    assert runs_of(db, twin)[0].id not in found


def test_a_cancelled_original_releases_its_twin_and_cancel_ends_a_twin(db: Settings) -> None:
    spec = nltv_spec(n_runs=1, n=2)
    project = add_design(db)
    first = _submit(db, project, spec, dispatch=False)
    twin = _submit(db, project, spec, dispatch=False)
    cancelled_twin = _submit(db, project, spec, dispatch=False)
    with write_session(db) as session:
        cancel_study(session, session.get_one(models.Study, cancelled_twin))
        assert session.get_one(models.Study, cancelled_twin).state == "cancelled"
    assert runs_of(db, cancelled_twin)[0].state == "cancelled"
    assert runs_of(db, cancelled_twin)[0].reused_from is None  # it copied nothing
    with write_session(db) as session:
        cancel_study(session, session.get_one(models.Study, first))
    (released,) = runs_of(db, twin)
    assert released.reused_from is None and REUSE_PENDING not in (released.checkpoint or {})
    start_embedded_pool(db)
    dispatch_pending(db)
    assert wait_for_study(db, twin) == "completed"
    assert runs_of(db, twin)[0].attempts == 1 and runs_of(db, first)[0].state == "cancelled"
    assert runs_of(db, cancelled_twin)[0].state == "cancelled"


def test_a_failed_original_releases_its_twin_to_be_computed(db: Settings) -> None:
    spec = nltv_spec(n_runs=1, n=2)
    project = add_design(db)
    first = _submit(db, project, spec, dispatch=False)
    twin = _submit(db, project, spec, dispatch=False)
    (original,) = runs_of(db, first)
    with write_session(db) as session:
        locked = lock_run_and_study(session, original.id)
        assert locked is not None
        end_run(session, *locked, RunState.failed, "chunk 0: SolverError: diverged")
    (released,) = runs_of(db, twin)
    assert released.state == "queued" and released.reused_from is None
    assert REUSE_PENDING not in (released.checkpoint or {})
    with session_factory(db)() as session:
        sent = set(session.scalars(select(models.OutboxMessage.task_id)))
    assert chunk_task_id(released.id, 0, 1) in sent
    start_embedded_pool(db)
    dispatch_pending(db)
    assert wait_for_study(db, twin) == "completed"
    assert runs_of(db, twin)[0].attempts == 1 and runs_of(db, first)[0].state == "failed"


def test_deleting_the_source_study_keeps_the_copies(db: Settings) -> None:
    start_embedded_pool(db)
    spec = nltv_spec(n_runs=1, n=2)
    project = add_design(db)
    first = _submit(db, project, spec)
    assert wait_for_study(db, first) == "completed"
    again = _submit(db, project, spec)
    assert wait_for_study(db, again) == "completed"
    (copy,) = runs_of(db, again)
    before_points, before_histories = _points(db, copy.id), _histories(db, copy.id)
    with write_session(db) as session:
        retention.delete_study(session, session.get_one(models.Study, first))
    (copy,) = runs_of(db, again)
    assert copy.reused_from is None and copy.state == "succeeded"  # SET NULL: source is gone
    assert _points(db, copy.id) == before_points
    after = _histories(db, copy.id)
    assert [h[:4] for h in after] == [h[:4] for h in before_histories]
    with session_factory(db)() as session:
        assert retention.orphaned_blobs(session) == []
