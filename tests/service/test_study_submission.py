"""Study submission (service.studies.submit_study) on SQLite: rows added and flushed, never
committed; an idempotency key is recorded and unique per project (replays are
service.idempotency's, tested with the API); nothing written for a bad spec."""

from __future__ import annotations

import uuid
from typing import Any

import pytest
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service import repository
from service.db import models
from service.db.session import engine_for, write_session
from service.settings import Settings
from service.studies import expand_space, submit_study
from service.study_spec import StudySpec, StudySpecError
from solver.design import parse_design
from solver.reference import reference_design_dict
from tests.kit.databases import add_design, count
from tests.kit.studies import MODES, nltv_spec, spec

pytestmark = pytest.mark.integration


def _submit(settings: Settings, body: dict[str, Any], key: str | None = None,
            design_id: uuid.UUID | None = None, project_id: uuid.UUID | None = None
            ) -> uuid.UUID:
    if design_id is None:
        project_id, design_id = add_design(settings)
    assert project_id is not None
    with write_session(settings) as session:
        study = submit_study(session, project_id=project_id,
                             design=session.get_one(models.Design, design_id),
                             spec=StudySpec.model_validate(body), idempotency_key=key,
                             chunk_points=2)
        return study.id


def test_submit_adds_runs_and_outbox_messages(sqlite_db: Settings) -> None:
    body = nltv_spec(n_runs=3, n=5, mode="continuation", direction="both")
    study_id = _submit(sqlite_db, body)
    with Session(engine_for(sqlite_db)) as session:
        study = session.get_one(models.Study, study_id)
        assert (study.state, study.n_runs, study.name) == ("queued", 3, "worker-test")
        assert StudySpec.model_validate(study.spec) == StudySpec.model_validate(body)
        runs = study.runs
        assert [r.parameters for r in runs] == [
            {"damping.mesh_ratio": 0.03 + 0.005 * i, "operating.pinion_torque": 200.0 + 20 * i}
            for i in range(3)]
        assert {(r.state, r.attempts, r.chunks_total, r.points_total) for r in runs} == {
            ("queued", 0, 6, 10)}
        messages = session.query(models.OutboxMessage).all()
        assert sorted((m.task, m.payload["chunk"], m.payload["attempt"]) for m in messages) == [
            ("hypodyn.run_chunk", 0, 1)] * 3
        assert {m.payload["run_id"] for m in messages} == {str(r.id) for r in runs}
        assert all(m.dispatched_at is None for m in messages)


def test_submit_flushes_but_never_commits(sqlite_db: Settings) -> None:
    project_id, design_id = add_design(sqlite_db)
    with Session(engine_for(sqlite_db)) as session:
        submit_study(session, project_id=project_id,
                     design=session.get_one(models.Design, design_id),
                     spec=StudySpec.model_validate(MODES))
        assert session.query(models.Run).count() == 1
        session.rollback()
    assert count(sqlite_db, models.Study) == count(sqlite_db, models.Run) == 0


def test_an_idempotency_key_is_recorded_and_unique_per_project(sqlite_db: Settings) -> None:
    project_id, design_id = add_design(sqlite_db)
    first = _submit(sqlite_db, MODES, "key-1", design_id, project_id)
    with pytest.raises(IntegrityError):  # never another study for the same key
        _submit(sqlite_db, MODES, "key-1", design_id, project_id)
    other = _submit(sqlite_db, MODES, "key-2", design_id, project_id)
    assert first != other
    with Session(engine_for(sqlite_db)) as session:
        assert session.get_one(models.Study, first).idempotency_key == "key-1"
    assert count(sqlite_db, models.Study) == 2
    # one message: the equal run of the second study waits for the first's (service.reuse)
    assert count(sqlite_db, models.OutboxMessage) == 1


def test_omitted_seed_is_drawn_and_stored(sqlite_db: Settings) -> None:
    body = spec({"kind": "lhs", "n": 3, "parameters": {"backlash": {"low": 1e-4, "high": 2e-4}}})
    study_id = _submit(sqlite_db, body)
    with Session(engine_for(sqlite_db)) as session:
        study = session.get_one(models.Study, study_id)
        stored = StudySpec.model_validate(study.spec)
        assert stored.space.seed is not None
        assert [r.parameters for r in study.runs] == expand_space(stored.space)


def _design_without_mesh_constant(settings: Settings) -> tuple[uuid.UUID, uuid.UUID]:
    project_id, _ = add_design(settings)
    body = reference_design_dict()
    del body["mesh_constant"]
    with write_session(settings) as session:
        row, _ = repository.get_or_create_design(session=session, project_id=project_id,
                                                 design=parse_design(body))
        return project_id, row.id


SUBMIT_ERRORS = [
    (spec({"kind": "grid", "parameters": {"backlash": [1e-4, -1e-4]}}), False,
     "space (run 1: backlash=-0.0001): invalid design:\nbacklash: Input should be greater "
     "than 0"),
    (spec({"kind": "grid", "parameters": {"teeth.pinion": [11.5]}}), False,
     "space.parameters.teeth.pinion: an integer field needs whole numbers, got 11.5"),
    (spec({"kind": "grid", "parameters": {"teeth.pinion": [11, 60]}}), False,
     "space (run 1: teeth.pinion=60): invalid design:\n(root): Value error, teeth.gear (41) "
     "must not be smaller than teeth.pinion (60)"),
    ({"mesh": {"kind": "ltca", "ltca_dataset_id": "00000000-0000-0000-0000-000000000001"},
      "analysis": {"kind": "modes"}}, False,
     "mesh.ltca_dataset_id: no LTCA dataset 00000000-0000-0000-0000-000000000001 in this "
     "project"),
    (MODES, True, "mesh.kind: 'constant' needs the design's mesh_constant block"),
    ({"mesh": {"kind": "builtin"}, "analysis": {"kind": "modes"},
      "space": {"parameters": {"mesh_constant.stiffness": [1e8]}}}, True,
     "space.parameters.mesh_constant.stiffness: the design has no 'mesh_constant' block to "
     "vary"),
]


@pytest.mark.parametrize("body,bare,message", SUBMIT_ERRORS,
                         ids=[m[:40] for *_, m in SUBMIT_ERRORS])
def test_specs_that_do_not_fit_the_design_write_nothing(
        sqlite_db: Settings, body: dict[str, Any], bare: bool, message: str) -> None:
    project_id, design_id = (_design_without_mesh_constant(sqlite_db) if bare
                             else add_design(sqlite_db))
    with pytest.raises(StudySpecError) as err:
        _submit(sqlite_db, body, design_id=design_id, project_id=project_id)
    assert str(err.value) == message
    for model in (models.Study, models.Run, models.OutboxMessage):
        assert count(sqlite_db, model) == 0
