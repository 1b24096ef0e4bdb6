"""Frequency sweeps: independent batches, continuation, jumps and the hysteresis band."""

from __future__ import annotations

import numpy as np
import pytest

from solver.design import Design
from solver.errors import SolverInputError
from solver.mesh_params import constant_mesh
from solver.nltv.steady import solve_point
from solver.nltv.sweep import dte_rms, sweep
from solver.nltv.system import NltvOptions, NltvSystem, build_nltv_system

pytestmark = pytest.mark.physics

FAST = NltvOptions(record_cycles=8, min_steps_per_cycle=64)


@pytest.fixture(scope="module")
def constant_system(design: Design) -> NltvSystem:
    return build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([1e-6 + 0j]))


def test_independent_sweep_equals_point_by_point(constant_system: NltvSystem) -> None:
    f = np.array([300.0, 1200.0, 3000.0])
    result = sweep(constant_system, f, options=FAST, workers=2)
    for freq, s in zip(f, result.sweeps["independent"], strict=True):
        alone = solve_point(constant_system, float(freq), FAST)
        np.testing.assert_array_equal(s.state, alone.state)  # deterministic on any thread
        assert s.status == "periodic"


def test_progress_reports_every_point(constant_system: NltvSystem) -> None:
    seen: list[tuple[int, int]] = []
    sweep(
        constant_system,
        [500.0, 900.0],
        options=FAST,
        workers=1,
        progress=lambda d, n: seen.append((d, n)),
    )
    assert seen == [(1, 2), (2, 2)]


def test_linear_regime_has_no_hysteresis(constant_system: NltvSystem) -> None:
    """Nominal load, 1 µm TE: no contact loss, so up and down sweeps coincide (§7.18)."""
    f = np.linspace(2800.0, 3600.0, 9)
    result = sweep(constant_system, f, mode="continuation", direction="both", options=FAST)
    np.testing.assert_allclose(result.dte_rms["up"], result.dte_rms["down"], rtol=1e-3)
    assert result.hysteresis_hz == () and result.jumps == ()


def _light_load_system(design: Design) -> NltvSystem:
    data = design.model_dump()
    data["damping"]["mesh_ratio"] = 0.01
    light = Design.model_validate(data)
    # 50 N·m: F̄ ≈ 2.5 kN; 8 µm of TE at the mesh mode drives the dynamic force past it
    return build_nltv_system(
        light, constant_mesh(light), te_amplitude=np.array([8e-6 + 0j]), pinion_torque=50.0
    )


def test_softening_jump_and_hysteresis_at_light_load(design: Design) -> None:
    system = _light_load_system(design)
    f = np.linspace(2550.0, 3000.0, 19)
    result = sweep(system, f, mode="continuation", direction="both", options=FAST)
    assert result.hysteresis_hz, "light load and low damping must give a multi-solution band"
    lo, hi = result.hysteresis_hz[0]
    up = [j for j in result.jumps if j.direction == "up"]
    down = [j for j in result.jumps if j.direction == "down"]
    assert up and down
    # softening (the resonance leans to lower frequency): the up sweep follows the small branch
    # and jumps UP; the down sweep stays on the large branch below that and jumps DOWN
    assert up[0].ratio > 1 and down[0].ratio < 1
    assert up[0].to_hz > down[0].from_hz
    assert lo <= up[0].to_hz and down[0].from_hz <= hi
    # outside the bands both sweeps coincide wherever both are periodic (the RMS of a
    # non-periodic recording is not a converged quantity, and is reported as such)
    outside = np.ones(f.size, dtype=bool)
    for a, b in result.hysteresis_hz:
        outside &= (f < a - 1e-9) | (f > b + 1e-9)
    periodic = np.array([u.status == d.status == "periodic" for u, d in
                         zip(result.sweeps["up"], result.sweeps["down"], strict=True)])
    outside &= periodic
    assert outside.sum() >= 10
    np.testing.assert_allclose(
        result.dte_rms["up"][outside], result.dte_rms["down"][outside], rtol=1e-3
    )
    assert dte_rms(system, result.sweeps["up"][0]) == pytest.approx(result.dte_rms["up"][0])


def test_bad_sweeps_are_rejected(constant_system: NltvSystem) -> None:
    with pytest.raises(SolverInputError, match="strictly ascending"):
        sweep(constant_system, [1000.0, 900.0])
    with pytest.raises(SolverInputError, match="direction must be 'up', 'down' or 'both'"):
        sweep(constant_system, [1000.0], mode="continuation", direction="sideways")  # type: ignore[arg-type]
