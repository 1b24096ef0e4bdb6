"""Outputs of the NLTV steady state (solver.nltv.outputs) and per-tooth force histories
(solver.nltv.history): identities, LTI limits and contact-loss physics (docs/formulation.md
§3.3, §5)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from solver.design import Design, parse_design
from solver.errors import SolverInputError
from solver.linear import contact_loss_band, frequency_response
from solver.mesh_params import MeshTable, constant_mesh
from solver.model import TH_GZ, TH_PZ, static_equilibrium
from solver.nltv.history import (
    NO_SLOT,
    all_tooth_histories,
    tooth_force_history,
)
from solver.nltv.outputs import (
    BACK_CONTACT,
    DRIVE_CONTACT,
    NO_CONTACT,
    mesh_harmonics,
    summarize,
    time_histories,
)
from solver.nltv.steady import SteadyState, solve_point
from solver.nltv.system import NltvOptions, NltvSystem, build_nltv_system
from solver.reference import reference_design_dict

pytestmark = pytest.mark.physics

#: Coarse options: 8 recorded cycles, 64 steps per cycle at least (more where ω_max asks).
COARSE = NltvOptions(record_cycles=8, min_steps_per_cycle=64)
#: A mesh frequency well away from contact loss at the nominal torque with 1 µm of TE, Hz.
F_LINEAR = 1000.0
#: Light load and large TE for contact loss (the LTI force amplitude is ~1.7 F̄ there).
LIGHT_TORQUE = 50.0
LARGE_TE = 20e-6
F_CONTACT_LOSS = 3000.0
#: Quasi-static mesh frequency for the multi-point mesh, Hz (seed: 100 Hz is non-resonant).
F_QUASI_STATIC = 100.0


# --------------------------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def constant_point(design: Design) -> tuple[NltvSystem, SteadyState]:
    system = build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([1e-6 + 0j]))
    return system, solve_point(system, F_LINEAR, COARSE)


@pytest.fixture(scope="module")
def light_point(design: Design) -> tuple[NltvSystem, SteadyState]:
    system = build_nltv_system(
        design,
        constant_mesh(design),
        te_amplitude=np.array([LARGE_TE + 0j]),
        pinion_torque=LIGHT_TORQUE,
    )
    return system, solve_point(system, F_CONTACT_LOSS, COARSE)


def _multi_table(design: Design) -> MeshTable:
    from solver.ltca import builtin
    from solver.synthesis import synthesize

    return synthesize(builtin.generate_ltca(design, [300.0]), design, model="multi")


@pytest.fixture(scope="module")
def multi_point(design: Design) -> tuple[NltvSystem, SteadyState, MeshTable]:
    table = _multi_table(design)
    system = build_nltv_system(design, table)
    return system, solve_point(system, F_QUASI_STATIC, COARSE), table


@pytest.fixture(scope="module")
def stiff_multi_point() -> tuple[NltvSystem, SteadyState]:
    """The reference design on 100× stiffer supports: the LTCA (rigid-body positions) and the
    14-DOF model then agree on the load sharing. ω_max grows ×10; a coarser step (ω_max dt ≤ 2,
    still RK4-stable) keeps the run short, and at 100 Hz the high modes barely respond."""
    data: dict[str, Any] = dict(reference_design_dict())
    for body in ("pinion", "gear"):
        support = data["supports"][body]
        support["stiffness"] = [100.0 * k for k in support["stiffness"]]
    design = parse_design(data)
    system = build_nltv_system(design, _multi_table(design))
    options = dataclasses.replace(COARSE, max_phase_per_step=2.0)
    return system, solve_point(system, F_QUASI_STATIC, options)


def _truncated(steady: SteadyState, cycles: int) -> SteadyState:
    n = cycles * steady.steps_per_cycle
    return dataclasses.replace(
        steady,
        time=steady.time[:n],
        roll_rows=steady.roll_rows[:n],
        state=steady.state[:n],
        force=steady.force[:n],
    )


# --------------------------------------------------------------------------------------------
# Harmonic analysis helper
# --------------------------------------------------------------------------------------------


def test_mesh_harmonics_recovers_amplitude_and_phase_over_whole_cycles() -> None:
    n_cycles, n_steps = 3, 40
    t = np.arange(n_cycles * n_steps) / n_steps  # in mesh periods
    x = 2.0 + 0.7 * np.cos(2 * np.pi * t + 0.3) + 0.2 * np.sin(2 * np.pi * 3 * t)
    c = mesh_harmonics(x, n_cycles, 4)
    np.testing.assert_allclose(c, [0.7 * np.exp(0.3j), 0.0, -0.2j, 0.0], atol=1e-13)


def test_mesh_harmonics_rejects_orders_at_nyquist_and_partial_cycles() -> None:
    with pytest.raises(SolverInputError, match="Nyquist order 4"):
        mesh_harmonics(np.zeros(16), 2, 4)
    with pytest.raises(SolverInputError, match="not 3 whole mesh cycles"):
        mesh_harmonics(np.zeros(16), 3, 1)


# --------------------------------------------------------------------------------------------
# Constant mesh without contact loss: the LTI limit (docs/formulation.md §7.11a, §7.14)
# --------------------------------------------------------------------------------------------


def test_constant_mesh_summary_equals_the_linear_response(
    constant_point: tuple[NltvSystem, SteadyState],
) -> None:
    system, steady = constant_point
    s = summarize(system, steady)
    static = static_equilibrium(system.model, system.model.design.operating.pinion_torque)
    lti = frequency_response(system.model, [F_LINEAR], te_amplitude=1e-6)
    amplitude = abs(complex(lti.net_force_loa[0]))

    assert s.status == "periodic" and s.period == 1 and s.recorded_cycles == 8
    assert s.mean_force == pytest.approx(static.total_mesh_force, rel=1e-9)
    assert s.force_harmonics[0] == pytest.approx(amplitude, rel=1e-4)
    assert abs(s.force_harmonic_phasors[0] - lti.net_force_loa[0]) < 1e-4 * amplitude
    assert np.all(s.force_harmonics[1:] < 1e-6 * amplitude)  # linear: no higher harmonics
    assert s.dynamic_force_rms == pytest.approx(amplitude / np.sqrt(2.0), rel=1e-4)
    assert s.dynamic_factor == pytest.approx(1.0 + amplitude / s.mean_force, rel=1e-4)
    assert s.dynamic_force_peak_to_peak == pytest.approx(2.0 * amplitude, rel=1e-3)
    # DTEs: harmonic, so rms·√2 is the LTI amplitude
    assert s.dte_rms * np.sqrt(2.0) == pytest.approx(abs(lti.dte[0, 0]), rel=1e-4)
    assert s.interface_dte_rms[0] * np.sqrt(2.0) == pytest.approx(abs(lti.dte[0, 0]), rel=1e-4)
    assert s.angular_dte_rms * np.sqrt(2.0) == pytest.approx(abs(lti.angular_dte[0]), rel=1e-4)
    # contact
    assert s.regime == "no_impact" and s.interface_regime == ("no_impact",)
    assert s.separation_fraction == 0.0 and not s.back_contact
    assert s.interface_min_deflection[0] > 0.0
    np.testing.assert_array_equal(s.interface_engaged_fraction, [1.0])


def test_constant_mesh_interface_outputs_reduce_to_the_single_force(
    constant_point: tuple[NltvSystem, SteadyState],
) -> None:
    system, steady = constant_point
    s = summarize(system, steady, n_harmonics=3)
    amplitude = s.force_harmonics[0]
    assert s.force_harmonics.shape == (3,) and s.interface_force_projection.shape == (1, 3)
    # one interface along L̄: the seed projection is the net force itself
    np.testing.assert_allclose(s.interface_force_projection[0], s.force_harmonic_phasors,
                               rtol=1e-12, atol=1e-12 * amplitude)
    # the quasi-static share of a constant mesh is the static force, so ΔF is the dynamic force
    assert s.interface_quasi_static_max[0] == pytest.approx(s.mean_force, rel=1e-9)
    assert s.interface_increment_max[0] == pytest.approx(amplitude, rel=1e-3)
    assert s.interface_increment_rms[0] == pytest.approx(s.dynamic_force_rms, rel=1e-6)
    assert s.interface_dynamic_factor[0] == pytest.approx(s.dynamic_factor, rel=1e-9)
    assert s.interface_force_mean[0] == pytest.approx(s.mean_force, rel=1e-12)
    assert s.pinion_torque == s.quasi_static_torque == 300.0


def test_time_histories_are_consistent_with_the_recording(
    constant_point: tuple[NltvSystem, SteadyState],
) -> None:
    system, steady = constant_point
    h = time_histories(system, steady)
    n, n_steps = steady.state.shape[0], steady.steps_per_cycle
    pitch = 2.0 * np.pi / system.teeth_pinion
    assert h.n_samples == n and h.interface_force.shape == (n, 1)
    np.testing.assert_array_equal(h.time, steady.time)
    # unwrapped roll: uniform steps of Δφ / n_steps through all cycles
    np.testing.assert_allclose(np.diff(h.roll_angle), pitch / n_steps, rtol=1e-9)
    np.testing.assert_array_equal(h.cycle, np.arange(n) // n_steps)
    # single point: F_net = F L and the scalar along L̄ is F
    loa = system.model.mean_line_of_action
    np.testing.assert_allclose(h.net_force_vector, h.interface_force * loa, rtol=1e-12)
    np.testing.assert_allclose(h.net_force, h.interface_force[:, 0], rtol=1e-12)
    q = steady.state[:, :14]
    ratio = system.teeth_pinion / system.teeth_gear
    np.testing.assert_allclose(h.angular_dte, ratio * q[:, TH_PZ] - q[:, TH_GZ], rtol=1e-12)
    np.testing.assert_allclose(h.interface_dte[:, 0], q @ system.model.h_tilde[0], rtol=1e-9)
    assert np.all(h.engaged) and np.all(h.contact_state == DRIVE_CONTACT)
    assert not h.time.flags.writeable and not h.contact_state.flags.writeable


# --------------------------------------------------------------------------------------------
# Light load near resonance: contact loss (docs/formulation.md §5, §7.11b)
# --------------------------------------------------------------------------------------------


def test_light_load_contact_loss_is_classified(
    light_point: tuple[NltvSystem, SteadyState],
) -> None:
    system, steady = light_point
    static = static_equilibrium(system.model, LIGHT_TORQUE)
    lti = frequency_response(system.model, [F_CONTACT_LOSS], te_amplitude=LARGE_TE)
    band = contact_loss_band(lti, static.total_mesh_force)
    assert band.mask[0], "precondition: the LTI force amplitude exceeds the mean force here"

    s = summarize(system, steady)
    h = time_histories(system, steady)
    assert s.status == "periodic"
    assert s.regime in ("single_sided", "double_sided")
    assert s.interface_regime == (s.regime,)  # single point: mesh = interface
    assert 0.0 < s.separation_fraction < 1.0
    assert s.interface_separation_fraction[0] == pytest.approx(s.separation_fraction)
    assert s.interface_min_deflection[0] < 0.0
    assert s.dynamic_factor > 2.0
    # F = k x + c ẋ in contact: the viscous term can pull (F < 0) just before separation
    assert s.min_force <= 0.0
    # the mean-torque balance fixes F̄ = T/λ_pz even with contact loss (to the sampling of the
    # non-smooth force by the step starts)
    assert s.mean_force == pytest.approx(static.total_mesh_force, rel=1e-2)
    # the gap carries no force (damping is gated by contact) and contact states follow x
    gap = h.engaged & (h.contact_state == NO_CONTACT)
    assert gap.any() and np.all(h.interface_force[gap] == 0.0)
    assert np.all(h.deflection[h.contact_state == DRIVE_CONTACT] > 0.0)
    assert np.all(h.deflection[gap] <= 0.0) and np.all(h.deflection[gap] >= -system.backlash)
    assert s.back_contact == bool(np.any(h.contact_state == BACK_CONTACT))
    # the light-load run reuses the mesh built at the nominal torque: its quasi-static share too
    assert s.pinion_torque == LIGHT_TORQUE and s.quasi_static_torque == 300.0


def test_small_backlash_gives_double_sided_impacts(design: Design) -> None:
    backlash = 10e-6
    system = build_nltv_system(
        design,
        constant_mesh(design),
        te_amplitude=np.array([LARGE_TE + 0j]),
        pinion_torque=LIGHT_TORQUE,
        backlash=backlash,
    )
    steady = solve_point(system, F_CONTACT_LOSS, COARSE)
    s = summarize(system, steady)
    h = time_histories(system, steady)
    assert s.status == "periodic" and s.backlash == backlash
    assert s.regime == "double_sided" and s.back_contact
    back = h.contact_state == BACK_CONTACT
    assert s.back_contact_fraction == pytest.approx(np.mean(back))
    assert s.interface_back_contact_fraction[0] == pytest.approx(s.back_contact_fraction)
    assert np.all(h.deflection[back] < -backlash)
    assert s.interface_min_deflection[0] < -backlash
    assert "mirrored" in s.coast_model
    # no sample is in two states: drive + gap + back = all
    assert s.separation_fraction + s.back_contact_fraction <= 1.0


# --------------------------------------------------------------------------------------------
# Time-varying multi-point mesh: per-tooth histories (seed Figures 7, 11–13)
# --------------------------------------------------------------------------------------------


def test_multi_point_quasi_static_summary(
    multi_point: tuple[NltvSystem, SteadyState, MeshTable],
) -> None:
    system, steady, table = multi_point
    s = summarize(system, steady)
    h = time_histories(system, steady)
    assert s.status == "periodic"
    # Σ_j F_j^qs over the cycle ≈ F̄ (the L_j are within a few degrees of L̄; the support
    # deflections move load between pairs of different λ_pz)
    assert np.mean(h.quasi_static_force.sum(axis=1)) == pytest.approx(s.mean_force, rel=0.02)
    # at 100 Hz the mesh never separates; the entering pair touches late inside its window
    # (the support deflections shift the load sharing), a per-interface, not a mesh, loss
    assert s.regime == "no_impact" and s.separation_fraction == 0.0
    assert s.interface_regime[int(np.argmax(table.pairs))] == "single_sided"
    assert s.dynamic_factor < 1.05
    assert s.interface_force_projection.shape == (table.n_interfaces, 5)
    loa = system.model.mesh.line_of_action
    loa = loa / np.linalg.norm(loa, axis=1, keepdims=True)
    np.testing.assert_allclose(s.interface_force_projection,
                               loa @ s.net_force_vector_phasors.T, rtol=1e-12)
    assert s.interface_engaged_fraction.sum() == pytest.approx(table.contact_ratio, abs=0.02)


def test_tooth_history_is_stitched_from_the_slots(
    multi_point: tuple[NltvSystem, SteadyState, MeshTable],
) -> None:
    system, steady, table = multi_point
    th = tooth_force_history(system, steady)
    labels = list(table.pairs)
    # first pair fully inside: the entering slot's label (its entry is mid-cycle)
    assert th.pair == max(labels)
    # starts and ends outside contact, at zero force
    assert th.force[0] == 0.0 and th.force[-1] == 0.0
    assert th.stiffness[0] == 0.0 and th.stiffness[-1] == 0.0 and th.stiffness[1] > 0.0
    assert th.roll_angle[1] == 0.0 and th.roll_angle[0] < 0.0
    assert th.engagement_cycles == pytest.approx(table.contact_ratio, abs=0.02)
    # identity: sample i in cycle m is slot pair − m of the recording
    cycle = th.sample_index // steady.steps_per_cycle
    held = th.slot != NO_SLOT
    np.testing.assert_array_equal(th.slot[held], th.pair - cycle[held])
    cols = np.searchsorted(table.pairs, th.slot[held])
    np.testing.assert_array_equal(th.force[held], steady.force[th.sample_index[held], cols])
    np.testing.assert_array_equal(th.dynamic_increment, th.force - th.quasi_static_force)
    # continuous across slot changes (the cycle boundaries), no large jump anywhere
    change = np.flatnonzero(np.diff(th.slot) != 0)
    inner = change[(th.slot[change] != NO_SLOT) & (th.slot[change + 1] != NO_SLOT)]
    assert inner.size == len(labels) - 1
    jumps = np.abs(th.force[inner + 1] - th.force[inner])
    assert np.all(jumps < 0.01 * th.peak_force)
    assert np.max(np.abs(np.diff(th.force))) < 0.05 * th.peak_force


def test_period_one_pairs_share_one_history(
    multi_point: tuple[NltvSystem, SteadyState, MeshTable],
) -> None:
    system, steady, _ = multi_point
    first = tooth_force_history(system, steady)
    second = tooth_force_history(system, steady, pair=first.pair + 1)
    np.testing.assert_allclose(second.force, first.force, atol=1e-5 * first.peak_force)
    np.testing.assert_allclose(second.time - first.time, 1.0 / steady.mesh_frequency_hz,
                               rtol=1e-9)
    histories = all_tooth_histories(system, steady)
    assert [x.pair for x in histories] == [first.pair]
    np.testing.assert_array_equal(histories[0].force, first.force)


def test_all_tooth_histories_follow_the_period(
    multi_point: tuple[NltvSystem, SteadyState, MeshTable],
) -> None:
    system, steady, table = multi_point
    first = tooth_force_history(system, steady).pair
    as_period_two = dataclasses.replace(steady, period=2)
    assert [x.pair for x in all_tooth_histories(system, as_period_two)] == [first, first + 1]
    # without a period: every pair whose engagement fits (8 cycles, 4 slots, mid-cycle entry)
    free = dataclasses.replace(steady, period=0, status="non_periodic")
    pairs = [x.pair for x in all_tooth_histories(system, free)]
    span = int(max(table.pairs) - min(table.pairs)) + 1
    assert pairs == list(range(first, first + steady.recorded_cycles - span + 1))


def test_stiff_supports_reproduce_the_ltca_load_share(
    stiff_multi_point: tuple[NltvSystem, SteadyState],
) -> None:
    system, steady = stiff_multi_point
    th = tooth_force_history(system, steady)
    assert np.max(np.abs(th.dynamic_increment)) < 0.02 * th.peak_quasi_static_force
    assert th.peak_force == pytest.approx(th.peak_quasi_static_force, rel=0.02)
    s = summarize(system, steady)
    assert s.regime == "no_impact" and set(s.interface_regime) == {"no_impact"}
    np.testing.assert_allclose(s.interface_dynamic_factor, 1.0, atol=0.02)


# --------------------------------------------------------------------------------------------
# Input errors
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n_harmonics", "match"),
    [(0, "n_harmonics: must be an integer ≥ 1"), (True, "n_harmonics: must be an integer"),
     (2.0, "n_harmonics: must be an integer"), (10_000, "reaches the Nyquist order")],
)
def test_summarize_rejects_bad_harmonic_counts(
    constant_point: tuple[NltvSystem, SteadyState], n_harmonics: Any, match: str
) -> None:
    system, steady = constant_point
    with pytest.raises(SolverInputError, match=match):
        summarize(system, steady, n_harmonics=n_harmonics)


def test_outputs_reject_a_recording_that_does_not_fit(
    constant_point: tuple[NltvSystem, SteadyState],
    multi_point: tuple[NltvSystem, SteadyState, MeshTable],
) -> None:
    system, steady = constant_point
    partial = dataclasses.replace(steady, state=steady.state[:-1])
    with pytest.raises(SolverInputError, match="not a whole number of mesh cycles"):
        summarize(system, partial)
    shifted = dataclasses.replace(steady, roll_rows=np.roll(steady.roll_rows, 1))
    with pytest.raises(SolverInputError, match="must start at a mesh-cycle start"):
        time_histories(system, shifted)
    multi_system = multi_point[0]
    mismatch = r"steady.force: shape \((\d+), 1\) does not match the system, expected \(\1, 4\)"
    with pytest.raises(SolverInputError, match=mismatch):
        summarize(multi_system, steady)
    empty = _truncated(steady, 0)
    with pytest.raises(SolverInputError, match="the recording is empty"):
        summarize(system, empty)


def test_tooth_history_errors(
    constant_point: tuple[NltvSystem, SteadyState],
    multi_point: tuple[NltvSystem, SteadyState, MeshTable],
) -> None:
    with pytest.raises(SolverInputError, match="need a multi-point mesh"):
        tooth_force_history(*constant_point)
    system, steady, table = multi_point
    span = int(max(table.pairs) - min(table.pairs)) + 1
    short = _truncated(steady, span - 1)
    with pytest.raises(SolverInputError, match=f"needs at least {span} recorded mesh cycles"):
        tooth_force_history(system, short)
    assert tooth_force_history(system, _truncated(steady, span)).pair == max(table.pairs)
    with pytest.raises(SolverInputError, match="pair 0 is not inside the recording"):
        tooth_force_history(system, steady, pair=0)
    with pytest.raises(SolverInputError, match="pair: must be an integer"):
        tooth_force_history(system, steady, pair=2.0)  # type: ignore[arg-type]
    long_period = dataclasses.replace(steady, period=8)
    with pytest.raises(SolverInputError, match="8 distinct engagements"):
        all_tooth_histories(system, long_period)
