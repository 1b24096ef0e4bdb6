"""A run's curves and figures of merit from its stored summary rows (service.kpis): jumps and
hysteresis bands by the solver's own rule, maxima and where they occur, contact loss."""

from __future__ import annotations

import uuid
from typing import Any

import pytest

from service.db.models import Run, RunKpi
from service.kpis import (
    DURABILITY_KPIS,
    SWEEP_KPIS,
    KpiFilter,
    durability_kpis,
    kpi_values,
    kpis_of_row,
    parameter_rows,
    run_curves,
    run_kpis,
)
from solver.nltv.sweep import HYSTERESIS_TOLERANCE, JUMP_RATIO

pytestmark = pytest.mark.unit

FREQS = [1000.0, 1100.0, 1200.0, 1300.0, 1400.0]
# a softening jump: up follows the upper branch to 1300 Hz and drops; down jumps up at 1200 Hz
UP = [1.0e-6, 1.2e-6, 1.5e-6, 3.4e-6, 1.0e-6]
DOWN = [1.0e-6, 1.2e-6, 1.5e-6, 1.0e-6, 1.0e-6]


def _rows(direction: str, dte: list[float], **columns: list[Any]) -> list[dict[str, Any]]:
    rows = []
    for k, (f, a) in enumerate(zip(FREQS, dte, strict=True)):
        row = {"direction": direction, "point_index": k, "mesh_frequency_hz": f, "dte_rms": a,
               "dte_peak_to_peak": 3 * a, "dynamic_force_rms": 1e9 * a,
               "dynamic_factor": 1.0 + 1e5 * a, "max_pair_force": 5000.0 + k,
               "separation_fraction": 0.0, "status": "periodic", "regime": "no_impact"}
        row.update({name: values[k] for name, values in columns.items()})
        rows.append(row)
    return rows


def test_jumps_and_bands_follow_the_solvers_rule() -> None:
    assert 3.4 / 1.5 > JUMP_RATIO and 1.5 / 1.0 <= JUMP_RATIO  # the data's premise
    rows = _rows("up", UP) + _rows("down", DOWN)
    curves = run_curves(reversed(rows), continuation=True)   # any order in
    assert list(curves.curves) == ["up", "down"]
    assert curves.curves["up"]["mesh_frequency_hz"] == FREQS  # ascending out
    up_jumps = [(j.direction, j.from_hz, j.to_hz) for j in curves.jumps]
    assert ("up", 1200.0, 1300.0) in up_jumps and ("up", 1300.0, 1400.0) in up_jumps
    # up and down differ beyond the tolerance only at 1300 Hz: one band of zero width there
    assert abs(3.4 - 1.0) / 3.4 > HYSTERESIS_TOLERANCE
    assert curves.bands_hz == ((1300.0, 1300.0),)


def test_an_independent_sweep_has_no_jumps() -> None:
    curves = run_curves(_rows("independent", UP), continuation=False)
    assert curves.jumps == () and curves.bands_hz == ()


def test_kpis_are_the_maxima_and_where_they_occur() -> None:
    separated = [0.0, 0.0, 0.1, 0.3, 0.0]
    rows = (_rows("up", UP, separation_fraction=separated)
            + _rows("down", DOWN, status=["periodic", "non_periodic", "max_cycles",
                                          "periodic", "periodic"]))
    kpis = run_kpis(run_curves(rows, continuation=True))
    assert (kpis.max_dte_rms, kpis.max_dte_rms_hz) == (3.4e-6, 1300.0)
    assert kpis.max_dte_peak_to_peak == pytest.approx(3 * 3.4e-6)
    assert kpis.max_dynamic_force_rms == pytest.approx(3.4e3)
    assert kpis.max_pair_force == 5004.0
    assert kpis.contact_loss is True and kpis.contact_loss_band_hz == (1200.0, 1300.0)
    assert kpis.max_separation_fraction == 0.3
    assert (kpis.points, kpis.points_not_periodic) == (10, 2)
    assert kpis.jumps == 2 and kpis.hysteresis_width_hz == 0.0


def test_undefined_values_are_none_and_never_a_maximum() -> None:
    rows = _rows("independent", UP, dynamic_factor=[float("nan"), None, 1.1, 1.2, float("inf")])
    curves = run_curves(rows, continuation=False)
    assert curves.curves["independent"]["dynamic_factor"] == [None, None, 1.1, 1.2, None]
    assert run_kpis(curves).max_dynamic_factor == 1.2
    empty = run_kpis(run_curves([], continuation=True))
    assert empty.max_dte_rms is None and empty.points == 0 and empty.contact_loss is False


def test_a_run_still_running_has_its_jumps_but_no_bands_yet() -> None:
    """Up done, down half done: up's jumps are there; up and down cannot be compared yet."""
    rows = _rows("up", UP) + _rows("down", DOWN)[3:]
    curves = run_curves(rows, continuation=True)
    assert curves.bands_hz == ()
    assert {(j.direction, j.to_hz) for j in curves.jumps} == {("up", 1300.0), ("up", 1400.0)}


def test_stored_columns_round_trip_and_the_band_is_two_columns() -> None:
    rows = _rows("up", UP, separation_fraction=[0.0, 0.1, 0.2, 0.0, 0.0]) + _rows("down", DOWN)
    kpis = run_kpis(run_curves(rows, continuation=True))
    values = kpi_values(kpis)
    assert list(values) == list(SWEEP_KPIS)
    assert (values["contact_loss_low_hz"], values["contact_loss_high_hz"]) == (1100.0, 1200.0)
    assert kpis_of_row(RunKpi(**values)) == kpis


def test_parameter_rows_keep_finite_numbers_only() -> None:
    run = Run(id=uuid.uuid4(), study_id=uuid.uuid4(), parameters={
        "operating.pinion_torque": 150, "backlash": 1.2e-4, "flag": True, "name": "x",
        "damping.mesh_ratio": float("nan")})
    rows = parameter_rows(run)
    assert [(r.path, r.value, r.run_id, r.study_id) for r in rows] == [
        ("operating.pinion_torque", 150.0, run.id, run.study_id),
        ("backlash", 1.2e-4, run.id, run.study_id)]


def test_durability_kpis_least_safety_factor_per_mode_and_largest_damage() -> None:
    damage = [{"mode": "bending", "safety_factor": 2.5, "damage_per_block": 1e-6},
              {"mode": "bending", "safety_factor": 1.7, "damage_per_block": 3e-6},
              {"mode": "bending", "safety_factor": None, "damage_per_block": 0.0},  # unloaded
              {"mode": "contact", "safety_factor": 1.1, "damage_per_block": 2e-5},
              {"mode": "contact", "safety_factor": 1.4, "damage_per_block": 4e-6}]
    assert durability_kpis(damage) == {"min_safety_factor_bending": 1.7,
                                       "min_safety_factor_contact": 1.1,
                                       "max_damage_per_block": 2e-5}
    assert durability_kpis([]) == dict.fromkeys(DURABILITY_KPIS)


@pytest.mark.parametrize(("text", "parsed"), [
    ("max_dte_rms>2e-6", ("max_dte_rms", ">", 2e-6)),
    ("param.operating.pinion_torque >= 100", ("param.operating.pinion_torque", ">=", 100.0)),
    ("contact_loss==True", ("contact_loss", "=", True)),
    ("state!=failed", ("state", "!=", "failed")),
    ("index<3", ("index", "<", 3.0)),
])
def test_kpi_filters_parse(text: str, parsed: tuple[str, str, Any]) -> None:
    f = KpiFilter.parse(text, ["operating.pinion_torque"])
    assert (f.column, f.op, f.value) == parsed


def test_kpi_filters_name_what_is_wrong() -> None:
    with pytest.raises(ValueError, match=r"^unknown parameter 'param.backlash'; columns: "
                                         r"index, state, max_dte_rms, .*, "
                                         r"param.operating.pinion_torque$"):
        KpiFilter.parse("param.backlash<1", ["operating.pinion_torque"])
    with pytest.raises(ValueError, match=r"^column 'jumps' needs a number, not 'many'$"):
        KpiFilter.parse("jumps>many", [])
