"""Study specifications: expansion of list / grid / LHS / Sobol spaces, validation messages, and
submission (rows added and flushed, never committed; nothing written for a bad spec)."""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError
from sqlalchemy.orm import Session
from worker_helpers import add_design, count, nltv_spec

from service import repository
from service.db import models
from service.db.session import engine_for, write_session
from service.settings import Settings
from service.studies import chunk_plan, expand_space, submit_study
from service.study_spec import SpaceSpec, StudySpec, StudySpecError, spec_error_text
from solver.design import parse_design
from solver.reference import reference_design_dict

MODES = {"mesh": {"kind": "constant"}, "analysis": {"kind": "modes"}}


def spec(space: dict[str, Any] | None = None, **parts: Any) -> dict[str, Any]:
    out: dict[str, Any] = {**MODES, **parts}
    if space is not None:
        out["space"] = space
    return out


def test_list_zips_equal_length_lists() -> None:
    space = SpaceSpec(kind="list", parameters={"backlash": [1e-4, 2e-4, 3e-4],
                                               "damping.mesh_ratio": [0.01, 0.02, 0.03]})
    assert space.size == 3
    assert expand_space(space) == [{"backlash": 1e-4, "damping.mesh_ratio": 0.01},
                                   {"backlash": 2e-4, "damping.mesh_ratio": 0.02},
                                   {"backlash": 3e-4, "damping.mesh_ratio": 0.03}]


def test_grid_is_the_cartesian_product_first_parameter_slowest() -> None:
    space = SpaceSpec(kind="grid", parameters={"backlash": [1e-4, 2e-4],
                                               "teeth.pinion": [9, 10, 11]})
    points = expand_space(space)
    assert space.size == len(points) == 6
    assert [(p["backlash"], p["teeth.pinion"]) for p in points] == [
        (1e-4, 9), (1e-4, 10), (1e-4, 11), (2e-4, 9), (2e-4, 10), (2e-4, 11)]
    assert all(isinstance(p["teeth.pinion"], int) for p in points)


def test_empty_space_is_one_run_of_the_design() -> None:
    assert expand_space(SpaceSpec()) == [{}]
    assert StudySpec.model_validate(MODES).space.size == 1


@pytest.mark.parametrize("kind,n", [("lhs", 12), ("sobol", 16)])
def test_sampled_spaces_have_n_points_inside_the_bounds_reproducibly(kind: str, n: int) -> None:
    bounds = {"backlash": {"low": 5e-5, "high": 2e-4},
              "supports.pinion.stiffness[0]": {"low": 2e8, "high": 6e8}}
    space = SpaceSpec.model_validate({"kind": kind, "n": n, "seed": 7, "parameters": bounds})
    points = expand_space(space)
    assert len(points) == n
    for path, b in bounds.items():
        values = np.array([p[path] for p in points])
        assert np.all((values >= b["low"]) & (values <= b["high"]))
        if kind == "lhs":  # one sample in each of the n strata
            strata = np.floor((values - b["low"]) / (b["high"] - b["low"]) * n)
            assert sorted(strata.astype(int)) == list(range(n))
    assert expand_space(space) == points
    other = expand_space(space.model_copy(update={"seed": 8}))
    assert other != points


def test_lhs_rounds_samples_of_integer_fields() -> None:
    space = SpaceSpec.model_validate({"kind": "lhs", "n": 6, "seed": 1,
                                      "parameters": {"teeth.pinion": {"low": 9, "high": 13}}})
    values = [p["teeth.pinion"] for p in expand_space(space)]
    assert all(isinstance(v, int) and 9 <= v <= 13 for v in values)


def test_chunks_cover_each_direction_in_sweep_order() -> None:
    s = StudySpec.model_validate(nltv_spec(n=5, mode="continuation", direction="both"))
    plan = chunk_plan(s.analysis, 2)
    assert [(c.direction, c.points) for c in plan] == [
        ("up", (0, 1)), ("up", (2, 3)), ("up", (4,)),
        ("down", (4, 3)), ("down", (2, 1)), ("down", (0,))]
    independent = StudySpec.model_validate(nltv_spec(n=5))
    assert [c.points for c in chunk_plan(independent.analysis, 3)] == [(0, 1, 2), (3, 4)]
    assert len(chunk_plan(StudySpec.model_validate(MODES).analysis, 3)) == 1


BAD_SPECS = [
    (spec({"kind": "grid", "parameters": {"supports.pinion.stifness[0]": [1.0]}}),
     "space.parameters: 'supports.pinion.stifness[0]': unknown field 'stifness' "
     "(known: stiffness)"),
    (spec({"kind": "grid", "parameters": {"damping.model": [1.0]}}),
     "space.parameters: 'damping.model' is not a numeric field"),
    (spec({"kind": "grid", "parameters": {"frames.pinion.origin": [1.0]}}),
     "space.parameters: 'frames.pinion.origin' is a vector, not a number; "
     "index it as frames.pinion.origin[i]"),
    (spec({"kind": "grid", "parameters": {"frames.pinion.origin[3]": [1.0]}}),
     "space.parameters: 'frames.pinion.origin[3]': index 3 is out of range (the vector has 3)"),
    (spec({"kind": "grid", "parameters": {"geometry": [1.0]}}),
     "space.parameters: 'geometry' is a group of fields, not a number; name one of: "
     "shaft_angle_deg, hypoid_offset, gear_mean_pitch_radius, pinion_mean_pitch_radius, "
     "gear_pitch_angle_deg, gear_mean_spiral_angle_deg, normal_pressure_angle_drive_deg, "
     "normal_pressure_angle_coast_deg, face_width, working_depth"),
    (spec({"kind": "lhs", "n": 4, "parameters": {"backlash": {"low": 2e-4, "high": 1e-4}}}),
     "space.parameters: 'backlash': low (0.0002) must be below high (0.0001)"),
    (spec({"kind": "sobol", "n": 10, "parameters": {"backlash": {"low": 1e-4, "high": 2e-4}}}),
     "space: sobol needs n a power of two (got 10; use 8 or 16)"),
    (spec({"kind": "lhs", "parameters": {"backlash": {"low": 1e-4, "high": 2e-4}}}),
     "space: n is required with kind 'lhs'"),
    (spec({"kind": "grid", "parameters": {"backlash": {"low": 1e-4, "high": 2e-4}}}),
     "space: parameters.backlash: grid needs a list of values, not {low, high}"),
    (spec({"kind": "list", "parameters": {"backlash": [1e-4, 2e-4], "teeth.pinion": [11]}}),
     "space: list needs equal-length lists, got backlash: 2, teeth.pinion: 1"),
    (spec({"kind": "grid", "parameters": {"backlash": []}}),
     "space.parameters: 'backlash': the list of values is empty"),
    (spec({"kind": "grid", "parameters": {"backlash": [1e-4, "x"]}}),
     "space.parameters: 'backlash': value 1 ('x') is not a finite number"),
    (spec({"kind": "grid", "n": 3, "parameters": {"backlash": [1e-4]}}),
     "space: n is only used with lhs and sobol, not 'grid'"),
    (spec({"kind": "grid", "parameters": {"backlash": [1e-4] * 101,
                                          "teeth.pinion": [11] * 101}}),
     "space: the space has 10201 points, more than 10000"),
    ({"mesh": {"kind": "ltca"}, "analysis": {"kind": "modes"}},
     "mesh: ltca_dataset_id is required with kind 'ltca'"),
    ({"mesh": {"kind": "builtin"}, "analysis": {"kind": "nltv"}},
     "analysis: sweep is required for kind 'nltv'"),
    ({"mesh": {"kind": "builtin"}, "analysis": {"kind": "lti", "sweep": {
        "start_hz": 900, "stop_hz": 100, "n": 3}}},
     "analysis.sweep: start_hz (900 Hz) must be below stop_hz (100 Hz) when n > 1"),
    ({**MODES, "colour": "red"}, "colour: Extra inputs are not permitted"),
]


@pytest.mark.parametrize("body,message", BAD_SPECS, ids=[m[:40] for _, m in BAD_SPECS])
def test_bad_specs_name_the_field_and_the_reason(body: dict[str, Any], message: str) -> None:
    with pytest.raises(ValidationError) as err:
        StudySpec.model_validate(body)
    assert spec_error_text(err.value) == message


# --------------------------------------------------------------------------------------------
# Submission
# --------------------------------------------------------------------------------------------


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


def test_same_idempotency_key_returns_the_same_study(sqlite_db: Settings) -> None:
    project_id, design_id = add_design(sqlite_db)
    first = _submit(sqlite_db, MODES, "key-1", design_id, project_id)
    again = _submit(sqlite_db, MODES, "key-1", design_id, project_id)
    other = _submit(sqlite_db, MODES, "key-2", design_id, project_id)
    assert first == again != other
    assert count(sqlite_db, models.Study) == 2
    assert count(sqlite_db, models.OutboxMessage) == 2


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
