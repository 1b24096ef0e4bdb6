"""The text limits of solver.fields fit the database columns the text is stored in, so an
accepted string can never be a PostgreSQL error (docs/input-validation.md)."""

from __future__ import annotations

import pytest
from sqlalchemy import String

from service.db import models
from solver.design import Design
from solver.durability.sn import material_from_mapping
from solver.errors import SolverInputError
from solver.fields import NAME_MAX, VERSION_MAX, WORD_MAX, text_problem

pytestmark = pytest.mark.unit


def _length(column: object) -> int | None:
    kind = getattr(column, "type", None)
    return kind.length if isinstance(kind, String) else None


@pytest.mark.parametrize("column, limit", [
    (models.Design.name, NAME_MAX),
    (models.Study.name, NAME_MAX),
    (models.Project.name, NAME_MAX),
    (models.LtcaDataset.source_tool, NAME_MAX),
    (models.LtcaDataset.source_version, VERSION_MAX),
    (models.ToothHistory.direction, WORD_MAX),
])
def test_limit_fits_its_column(column: object, limit: int) -> None:
    length = _length(column)
    assert length is not None and limit <= length


def test_design_name_limit_is_the_shared_one() -> None:
    assert Design.model_json_schema()["properties"]["name"]["maxLength"] == NAME_MAX


@pytest.mark.parametrize("text, multiline, problem", [
    ("plain name", False, None),
    ("tab\tand\nlines\r\n", True, None),
    ("tab\t", False, "contains the control character U+0009 at position 3; control characters "
                     "are not allowed"),
    ("del\x7f", True, "contains the control character U+007F at position 3; control characters "
                      "other than tab and line breaks are not allowed"),
    ("c1\x85", False, "contains the control character U+0085 at position 2; control characters "
                      "are not allowed"),
    ("ünïcödé ✓ 歯車", False, None),
])
def test_text_problem(text: str, multiline: bool, problem: str | None) -> None:
    assert text_problem(text, NAME_MAX, multiline) == problem


@pytest.mark.parametrize("material, message", [
    ({"critical_damage": True}, "material.critical_damage: must be a finite number > 0, got True"),
    ({"bending": {"slope": True}}, "material.bending.slope: must be a finite number > 0, got True"),
    ({"contact": {"static_cycles": False}},
     "material.contact.static_cycles: must be > 0 and below knee_cycles (5e+07), got False"),
])
def test_durability_material_numbers_refuse_booleans(material: dict[str, object],
                                                     message: str) -> None:
    """The durability request's free-form material takes numbers, not booleans."""
    with pytest.raises(SolverInputError) as info:
        material_from_mapping(material)
    assert str(info.value) == message
