"""The design model: the reference design validates, and every bad input is rejected with its
field path and the reason (nothing else reaches the solver)."""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest

from solver.design import Design, parse_design
from solver.errors import SolverInputError
from solver.reference import reference_design_dict

pytestmark = pytest.mark.unit


def _with(path: str, value: Any) -> dict[str, Any]:
    data: dict[str, Any] = copy.deepcopy(reference_design_dict())
    *parents, last = path.split(".")
    node: Any = data
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node[key]
    node[last] = value
    return data


def _error(data: dict[str, Any]) -> str:
    with pytest.raises(SolverInputError) as info:
        parse_design(data)
    return str(info.value)


def test_reference_design_validates_and_round_trips() -> None:
    d = parse_design(reference_design_dict())
    assert (d.teeth.pinion, d.teeth.gear) == (11, 41)
    assert Design.model_validate(d.model_dump()) == d
    np.testing.assert_array_equal(d.frames.pinion.axes[:, 2], [1.0, 0.0, 0.0])
    assert d.supports.pinion.matrix()[5, 5] == 0.0       # torsion is carried by the shafts


@pytest.mark.parametrize(("path", "value", "message"), [
    ("bodies.pinion.mass", -3.0, "bodies.pinion.mass: Input should be greater than 0"),
    ("bodies.gear.inertia", [0.035, 0.0, 0.06], "bodies.gear.inertia.1: Input should be greater"),
    ("teeth.pinion", 4, "teeth.pinion: Input should be greater than or equal to 5"),
    ("backlash", math.nan, "backlash: Input should be a finite number"),
    ("shafts.gear_to_load.torsional_stiffness", math.inf,
     "shafts.gear_to_load.torsional_stiffness: Input should be a finite number"),
    ("frames.gear.x", [1.0, 0.1, 0.0], "frames.gear: Value error, axis x must be a unit vector"),
    ("frames.pinion.y", [1.0, 0.0, 0.0],
     "frames.pinion: Value error, axes x, y, z are not orthonormal"),
    ("frames.gear.z", [0.0, 0.0, -1.0], "frames.gear: Value error, axes x, y, z are left-handed"),
    ("mesh_constant.line_of_action", [0.5, 0.5, 0.5],
     "mesh_constant.line_of_action: Value error, line_of_action must be a unit vector"),
    ("damping.model", "rayleigh", "damping.model: Input should be 'element' or 'modal'"),
    ("damping.mesh_ratio", 1.2, "damping.mesh_ratio: Input should be less than 1"),
    ("geometry.face_width", 0.2, "face_width 0.2 m must be smaller than gear_mean_pitch_radius"),
    ("teeth.gear", 9, "teeth.gear (9) must not be smaller than teeth.pinion (11)"),
    ("bodies.pinion.colour", "red", "bodies.pinion.colour: Extra inputs are not permitted"),
])
def test_bad_field_is_named_with_the_reason(path: str, value: Any, message: str) -> None:
    assert message in _error(_with(path, value))


def test_every_problem_is_listed_at_once() -> None:
    data = _with("bodies.pinion.mass", 0.0)
    data["teeth"]["pinion"] = 2
    text = _error(data)
    assert "bodies.pinion.mass" in text and "teeth.pinion" in text


def _matrix(diag: list[float], coupling: float = 0.0) -> list[list[float]]:
    k = np.diag(diag)
    k[0, 4] = k[4, 0] = coupling
    return k.tolist()


def test_full_support_matrix_is_accepted_with_its_cross_terms() -> None:
    k = _matrix([4e8, 4e8, 3e8, 2e6, 2e6, 0.0], coupling=1e7)
    d = parse_design(_with("supports.pinion.stiffness", k))
    np.testing.assert_array_equal(d.supports.pinion.matrix(), np.array(k))


@pytest.mark.parametrize(("k", "message"), [
    (_matrix([4e8, 4e8, 3e8, 2e6, 2e6, 1e5]), "the θz row and column must be zero"),
    ((np.diag([4e8, 4e8, 3e8, 2e6, 2e6, 0.0]) + np.eye(6, k=1) * 1e6).tolist(),
     "must be symmetric"),
    (_matrix([4e8, 4e8, 3e8, 2e6, 2e6, 0.0], coupling=1e9),
     "is not positive semi-definite"),
    ([[1.0] * 5] * 5, "or a 6×6 matrix, got 5 rows of [5] terms"),
])
def test_bad_support_matrix_says_why(k: Any, message: str) -> None:
    text = _error(_with("supports.pinion.stiffness", k))
    assert "supports.pinion.stiffness" in text and message in text


def test_wrong_number_of_diagonal_terms_is_explained() -> None:
    text = _error(_with("supports.gear.stiffness", [6e8, 6e8, 4e8, 5e6]))
    assert "supports.gear.stiffness: Value error, must be 5 diagonal terms" in text
    assert "got 4 numbers" in text
    assert "must be positive" in _error(_with("supports.gear.stiffness", [6e8, 6e8, 4e8, 5e6, -1]))
