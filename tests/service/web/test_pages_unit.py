"""What the study browser and the report compute from stored rows, without a database: the
worst tooth per Miner variant, member, flank and mode; the parameters a study varies."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from service.durability.results import worst_teeth
from service.study_report import varied_parameters

pytestmark = pytest.mark.unit


def _row(miner: str, member: str, flank: str, mode: str, tooth: int, damage: float,
         safety: float | None) -> Any:
    return SimpleNamespace(miner=miner, member=member, flank=flank, mode=mode, tooth=tooth,
                           damage_per_block=damage, safety_factor=safety, life_h=None,
                           max_stress_pa=1e8 * (tooth + 1), static_ok=tooth != 1)


def test_the_worst_tooth_of_each_group_in_table_order() -> None:
    rows = [_row("haibach", "gear", "drive", "bending", 3, 1e-9, 2.0),
            _row("elementary", "gear", "drive", "bending", 1, 2e-6, 1.5),
            _row("elementary", "gear", "drive", "bending", 2, 5e-6, 1.2),
            _row("elementary", "pinion", "coast", "contact", 0, 0.0, None),
            _row("elementary", "pinion", "coast", "contact", 4, 0.0, 3.0),  # tie: lower SF
            _row("elementary", "pinion", "drive", "contact", 7, 1e-7, 1.9)]
    worst = worst_teeth(rows)
    assert [(w.miner, w.member, w.flank, w.mode, w.tooth) for w in worst] == [
        ("elementary", "pinion", "drive", "contact", 7),
        ("elementary", "pinion", "coast", "contact", 4),
        ("elementary", "gear", "drive", "bending", 2),
        ("haibach", "gear", "drive", "bending", 3)]
    gear = worst[2]  # over the group's two teeth: least safety factor, largest stress
    assert (gear.safety_factor, gear.max_stress_pa, gear.static_ok, gear.teeth) == (
        1.2, 3e8, False, 2)
    assert worst[1].safety_factor == 3.0  # None is infinite: the finite one is the least


def test_varied_parameters_are_the_spaces_else_those_that_differ() -> None:
    def run(**p: float) -> Any:
        return SimpleNamespace(parameters=p)

    runs = [run(backlash=1e-4, torque=100.0), run(backlash=1e-4, torque=200.0),
            run(backlash=1e-4, torque=100.0, extra=1.0)]
    named = SimpleNamespace(spec={"space": {"parameters": {"torque": [100, 200], "x": [1]}}})
    assert varied_parameters(named, runs) == ["torque", "x"]
    unnamed = SimpleNamespace(spec={})
    assert varied_parameters(unnamed, runs) == ["torque"]  # "extra": one value, one run
    assert varied_parameters(unnamed, runs[:1]) == ["backlash", "torque"]  # one run: all
