"""The reference design (an automotive-class 11×41 hypoid pair, engineering estimate)."""

from __future__ import annotations

import json
from importlib import resources

from solver.design import Design, parse_design


def reference_design_dict() -> dict[str, object]:
    """The reference design as parsed JSON (a fresh copy each call)."""
    text = resources.files("solver").joinpath("data/reference-design.json").read_text("utf-8")
    data: dict[str, object] = json.loads(text)
    return data


def reference_design() -> Design:
    """The reference design, validated.

    Examples
    --------
    >>> reference_design().operating.pinion_torque
    300.0
    """
    return parse_design(reference_design_dict())
