"""Design variants (service.design_paths.with_parameters): a run's values are set on the parsed
design and validated as a whole, so rules across fields see every value of the run together,
whatever the order the parameters come in."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from service.design_paths import FieldPathError, with_parameters
from solver.design import Design, parse_design
from solver.errors import SolverInputError
from solver.reference import reference_design, reference_design_dict

pytestmark = pytest.mark.unit


def _six_by_six() -> Design:
    """The reference design with the pinion support given as a full (diagonal) 6×6 matrix."""
    data: Any = reference_design_dict()
    diagonal = data["supports"]["pinion"]["stiffness"]
    data["supports"]["pinion"]["stiffness"] = [  # the θz row and column stay zero
        [diagonal[i] if i == j < len(diagonal) else 0.0 for j in range(6)] for i in range(6)]
    return parse_design(data)


@pytest.mark.parametrize("order", [("teeth.pinion", "teeth.gear"),
                                   ("teeth.gear", "teeth.pinion")])
def test_a_rule_across_fields_sees_all_of_a_runs_values(order: tuple[str, str]) -> None:
    values = {"teeth.pinion": 45, "teeth.gear": 50}
    variant = with_parameters(reference_design(), {p: values[p] for p in order})
    assert (variant.teeth.pinion, variant.teeth.gear) == (45, 50)


def test_a_rotated_frame_is_one_change() -> None:
    """Rotating a body frame changes six axis components; each alone is not a unit vector."""
    design = reference_design()
    c, s = math.cos(math.radians(10.0)), math.sin(math.radians(10.0))
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    x = rotation @ np.array(design.frames.gear.x)
    y = rotation @ np.array(design.frames.gear.y)
    parameters = {f"frames.gear.x[{i}]": float(x[i]) for i in range(3)}
    parameters |= {f"frames.gear.y[{i}]": float(y[i]) for i in range(3)}
    variant = with_parameters(design, parameters)
    np.testing.assert_allclose(variant.frames.gear.x, x)
    np.testing.assert_allclose(variant.frames.gear.z, design.frames.gear.z)


def test_a_symmetric_pair_of_support_terms() -> None:
    design = _six_by_six()
    both = {"supports.pinion.stiffness[0][1]": 1e6, "supports.pinion.stiffness[1][0]": 1e6}
    matrix = with_parameters(design, both).supports.pinion.stiffness
    assert matrix[0][1] == matrix[1][0] == 1e6
    with pytest.raises(SolverInputError, match="symmetric"):
        with_parameters(design, {"supports.pinion.stiffness[0][1]": 1e6})


def test_every_invalid_field_is_listed_from_the_root() -> None:
    with pytest.raises(SolverInputError) as err:
        with_parameters(reference_design(), {"backlash": -1.0,
                                             "supports.pinion.stiffness[0]": -2.0})
    assert str(err.value) == (
        "invalid design:\nsupports.pinion.stiffness: Value error, the 5 diagonal terms must be "
        "positive\nbacklash: Input should be greater than 0")


def test_paths_the_design_cannot_take_name_the_block() -> None:
    with pytest.raises(FieldPathError) as err:
        with_parameters(reference_design(), {"supports.pinion.stiffness[7]": 1.0})
    assert err.value.path == "supports.pinion.stiffness[7]"
    assert err.value.msg == ("the design's 'supports.pinion.stiffness' has 5 entries, index 7 "
                             "is out of range")


def test_no_parameters_is_the_design_itself() -> None:
    design = reference_design()
    assert with_parameters(design, {}) is design
