"""Study specifications: expansion of list / grid / LHS / Sobol spaces, the chunk plan and the
validation messages (no database; submission is in test_study_submission.py)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from service.studies import chunk_plan, expand_space
from service.study_spec import SpaceSpec, StudySpec, spec_error_text
from tests.kit.studies import MODES, nltv_spec, spec

pytestmark = pytest.mark.unit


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
     "space: n is only used with lhs, sobol and saltelli, not 'grid'"),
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
