"""Mesh synthesis: docs/formulation.md §7 items 1-3 (identities on arbitrary cells) and the table
API."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from solver.design import Design
from solver.errors import SolverInputError
from solver.geometry import directional_vector
from solver.ltca.data import ContactCells, LtcaData, LtcaLoadCase
from solver.mesh_params import physical_pairs
from solver.synthesis import (
    SynthesisOptions,
    Wrench,
    cell_wrench,
    central_axis_point,
    synthesize,
)

pytestmark = pytest.mark.physics


def _all_cells_wrench(lc: LtcaLoadCase) -> Wrench:
    c = lc.cells
    return cell_wrench(c.position, c.normal, c.force, c.roll_index, lc.n_roll)


# --- §7.1 force and moment reconstruction ------------------------------------------------------


def test_force_and_moment_are_reconstructed(random_ltca: LtcaData, design: Design) -> None:
    lc = random_ltca.load_cases[0]
    table = synthesize(
        random_ltca, design, model="single", options=SynthesisOptions(closure="centroid")
    )
    c = lc.cells
    for k in range(lc.n_roll):
        sel = c.roll_index == k
        f = (c.force[sel, None] * c.normal[sel]).sum(axis=0)
        m = np.cross(c.position[sel], c.force[sel, None] * c.normal[sel]).sum(axis=0)
        np.testing.assert_allclose(table.force_vector[k, 0], f, rtol=1e-14, atol=0)
        r = table.mesh_point[k, 0]
        loa = f / np.linalg.norm(f)
        residual = np.cross(r, f) - (m - (m @ loa) * loa)  # (R × F − M)_⊥
        assert np.linalg.norm(residual) < 1e-12 * np.linalg.norm(m)
        assert table.dropped_couple[k, 0] == pytest.approx(
            abs(m @ loa) / np.linalg.norm(m), rel=1e-12
        )
    # hypoid-like scattered normals are not parallel: a real couple is dropped, and reported
    assert np.all(table.dropped_couple > 1e-6)


# --- §7.2 invariances --------------------------------------------------------------------------


def test_directional_vector_is_invariant_along_the_line_of_action(
    random_ltca: LtcaData, design: Design
) -> None:
    t = synthesize(random_ltca, design, model="multi")
    fp = design.frames.pinion
    for s in (-0.05, 0.01, 0.3):
        moved = t.mesh_point + s * t.line_of_action
        h = directional_vector(moved, t.line_of_action, fp.origin_array, fp.axes)
        np.testing.assert_allclose(h, t.h_pinion, rtol=0, atol=1e-15)


def _translated(lc: LtcaLoadCase, d: np.ndarray) -> LtcaLoadCase:
    c = lc.cells
    cells = ContactCells(c.roll_index, c.pair, c.flank, c.position - d, c.normal, c.force)
    return dataclasses.replace(lc, cells=cells)


def _design_translated(design: Design, d: np.ndarray) -> Design:
    data = design.model_dump()
    for body in ("pinion", "gear"):
        data["frames"][body]["origin"] = tuple(np.array(data["frames"][body]["origin"]) - d)
    return Design.model_validate(data)


def test_translating_the_frame_shifts_the_mesh_point_and_keeps_h(
    random_ltca: LtcaData, design: Design
) -> None:
    d = np.array([0.3, -0.2, 0.11])
    moved = LtcaData(
        random_ltca.teeth_pinion,
        random_ltca.teeth_gear,
        (_translated(random_ltca.load_cases[0], d),),
    )
    a = synthesize(random_ltca, design, model="multi")
    b = synthesize(moved, _design_translated(design, d), model="multi")
    np.testing.assert_allclose(b.mesh_point, a.mesh_point - d, rtol=0, atol=1e-13)
    np.testing.assert_allclose(b.h_pinion, a.h_pinion, rtol=0, atol=1e-13)
    np.testing.assert_allclose(b.h_gear, a.h_gear, rtol=0, atol=1e-13)


def test_scaling_the_forces_keeps_geometry(random_ltca: LtcaData, design: Design) -> None:
    lc = random_ltca.load_cases[0]
    c = lc.cells
    scaled = dataclasses.replace(
        lc, cells=ContactCells(c.roll_index, c.pair, c.flank, c.position, c.normal, 7.5 * c.force)
    )
    a = synthesize(random_ltca, design, model="multi")
    b = synthesize(LtcaData(11, 41, (scaled,)), design, model="multi")
    np.testing.assert_allclose(b.force_vector, 7.5 * a.force_vector, rtol=1e-13)
    np.testing.assert_allclose(b.moment, 7.5 * a.moment, rtol=1e-13)
    for name in ("line_of_action", "mesh_point", "h_pinion", "h_gear"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-12, atol=1e-15)


def test_torque_closure_keeps_both_spin_torques(random_ltca: LtcaData, design: Design) -> None:
    """The default closure drops only a couple normal to both spin axes."""
    lc = random_ltca.load_cases[0]
    t = synthesize(random_ltca, design, model="multi")
    c = lc.cells
    fp, fg = design.frames.pinion, design.frames.gear
    for k in range(lc.n_roll):
        for j, pair in enumerate(t.pairs):
            sel = (c.roll_index == k) & (c.pair == pair)
            fv = c.force[sel, None] * c.normal[sel]
            for frame, h in ((fp, t.h_pinion), (fg, t.h_gear)):
                torque = np.cross(c.position[sel] - frame.origin_array, fv).sum(axis=0)
                z = frame.axes[:, 2]
                assert h[k, j, 5] * t.force[k, j] == pytest.approx(torque @ z, rel=1e-12)
    assert np.all(t.dropped_couple > 0)


def test_mesh_point_closures_differ_but_give_the_same_dynamics(
    random_ltca: LtcaData, design: Design
) -> None:
    a = synthesize(random_ltca, design, options=SynthesisOptions(closure="centroid"))
    b = synthesize(random_ltca, design, options=SynthesisOptions(closure="origin"))
    assert np.max(np.linalg.norm(a.mesh_point - b.mesh_point, axis=-1)) > 1e-3
    np.testing.assert_allclose(a.h_pinion, b.h_pinion, rtol=0, atol=1e-13)
    np.testing.assert_allclose(a.h_gear, b.h_gear, rtol=0, atol=1e-13)


# --- §7.3 additivity -----------------------------------------------------------------------------


def test_pair_wrenches_add_up_to_the_mesh(random_ltca: LtcaData, design: Design) -> None:
    single = synthesize(random_ltca, design, model="single")
    multi = synthesize(random_ltca, design, model="multi")
    np.testing.assert_allclose(
        multi.force_vector.sum(axis=1), single.force_vector[:, 0], rtol=1e-13
    )
    np.testing.assert_allclose(multi.moment.sum(axis=1), single.moment[:, 0], rtol=1e-13)


def test_single_point_rebuilt_from_pair_sums_equals_single_point_from_cells(
    random_ltca: LtcaData, design: Design
) -> None:
    lc = random_ltca.load_cases[0]
    c = lc.cells
    n_if = 3
    slot = np.searchsorted(np.array([-1, 0, 1]), c.pair)
    per_pair = cell_wrench(
        c.position, c.normal, c.force, c.roll_index * n_if + slot, lc.n_roll * n_if
    )
    stacked = Wrench(
        *(
            a.reshape(lc.n_roll, n_if, *a.shape[1:])
            for a in (per_pair.force, per_pair.moment, per_pair.force_sum, per_pair.first_moment)
        )
    )
    rebuilt, rho_rebuilt = central_axis_point(stacked.total(axis=1))
    direct, rho_direct = central_axis_point(_all_cells_wrench(lc))
    np.testing.assert_allclose(rebuilt, direct, rtol=1e-13)
    np.testing.assert_allclose(rho_rebuilt, rho_direct, rtol=1e-12)


# --- TE conversion and stiffness definitions on the table --------------------------------------


def test_translational_te_is_the_angular_te_times_lambda_gz(
    random_ltca: LtcaData, design: Design
) -> None:
    lc = random_ltca.load_cases[0]
    t = synthesize(random_ltca, design, model="multi")
    np.testing.assert_allclose(t.te_loaded, t.h_gear[..., 5] * lc.te_loaded[:, None], rtol=1e-15)
    np.testing.assert_allclose(t.te_unloaded, t.h_gear[..., 5] * lc.te_unloaded, rtol=1e-15)
    np.testing.assert_allclose(t.stiffness, t.force / (t.te_loaded - t.te_unloaded), rtol=1e-14)


def test_common_unloaded_te_uses_the_mesh_minimum(random_ltca: LtcaData, design: Design) -> None:
    lc = random_ltca.load_cases[0]
    t = synthesize(random_ltca, design, options=SynthesisOptions(unloaded_te="common"))
    expected = t.h_gear[..., 5] * lc.te_unloaded.min(axis=1)[:, None]
    np.testing.assert_allclose(t.te_unloaded, expected, rtol=1e-15)
    per_pair = synthesize(random_ltca, design)
    assert not np.allclose(per_pair.stiffness, t.stiffness)


def test_grazing_pairs_are_out_of_contact(random_ltca: LtcaData, design: Design) -> None:
    lc = random_ltca.load_cases[0]
    c = lc.cells
    weak = np.where((c.pair == 1) & (c.roll_index == 2), 1e-9, 1.0)
    lc2 = dataclasses.replace(
        lc, cells=ContactCells(c.roll_index, c.pair, c.flank, c.position, c.normal, c.force * weak)
    )
    t = synthesize(LtcaData(11, 41, (lc2,)), design, model="multi")
    assert not t.in_contact[2, 2] and t.stiffness[2, 2] == 0.0
    assert t.in_contact[2, 1] and t.stiffness[2, 1] > 0


def test_mean_parameters_reproduce_the_mean_force(random_ltca: LtcaData, design: Design) -> None:
    t = synthesize(random_ltca, design, model="multi")
    m = t.mean()
    np.testing.assert_allclose(
        m.stiffness * (m.te_loaded - m.te_unloaded), t.force.mean(axis=0), rtol=1e-12
    )
    np.testing.assert_allclose(np.linalg.norm(m.line_of_action, axis=1), 1.0, rtol=1e-14)


# --- interpolation and phasing -----------------------------------------------------------------


def test_interpolation_reproduces_the_samples(random_ltca: LtcaData, design: Design) -> None:
    for kind in ("single", "multi"):
        t = synthesize(random_ltca, design, model=kind)  # type: ignore[arg-type]
        s = t.evaluate(t.roll_angles)
        np.testing.assert_allclose(s.stiffness, t.stiffness, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(s.h_gear, t.h_gear, rtol=1e-12, atol=1e-15)


def test_single_point_parameters_are_periodic(random_ltca: LtcaData, design: Design) -> None:
    t = synthesize(random_ltca, design, model="single")
    phi = np.linspace(0.0, t.mesh_pitch, 37)
    a, b = t.evaluate(phi), t.evaluate(phi + 3 * t.mesh_pitch)
    np.testing.assert_allclose(b.stiffness, a.stiffness, rtol=1e-10)
    np.testing.assert_allclose(b.mesh_point, a.mesh_point, rtol=1e-10)


def test_slots_are_periodic_and_relabel_physical_pairs(
    random_ltca: LtcaData, design: Design
) -> None:
    t = synthesize(random_ltca, design, model="multi")
    phi = t.roll_angles[0] + np.linspace(0.05, 0.95, 23) * t.mesh_pitch
    now, later = t.evaluate(phi), t.evaluate(phi + t.mesh_pitch)
    np.testing.assert_allclose(later.stiffness, now.stiffness, rtol=1e-12)
    np.testing.assert_array_equal(physical_pairs(t, phi), np.tile(t.pairs, (23, 1)))
    np.testing.assert_array_equal(
        physical_pairs(t, phi + 2 * t.mesh_pitch), np.tile(t.pairs + 2, (23, 1))
    )


# --- bad input ---------------------------------------------------------------------------------


def test_unknown_option_names_the_field_and_legal_values() -> None:
    legal = r"\['torque', 'centroid', 'origin'\]"
    with pytest.raises(SolverInputError, match=rf"closure must be one of {legal}, not 'middle'"):
        SynthesisOptions(closure="middle")  # type: ignore[arg-type]


def test_tooth_counts_must_match_the_design(random_ltca: LtcaData, design: Design) -> None:
    bad = LtcaData(12, 41, random_ltca.load_cases)
    with pytest.raises(SolverInputError, match="LTCA tooth counts 12/41 disagree"):
        synthesize(bad, design)


def test_incremental_stiffness_needs_two_load_cases(random_ltca: LtcaData, design: Design) -> None:
    with pytest.raises(SolverInputError, match="needs a second load case"):
        synthesize(random_ltca, design, options=SynthesisOptions(stiffness="incremental"))


def test_te_that_contradicts_the_forces_is_rejected(random_ltca: LtcaData, design: Design) -> None:
    lc = random_ltca.load_cases[0]
    te0 = np.array(lc.te_unloaded)
    te0[3, 1] = lc.te_loaded[3] * 1.5
    bad = dataclasses.replace(lc, te_unloaded=te0)
    with pytest.raises(SolverInputError, match="roll 3, pair 0: loaded TE does not exceed"):
        synthesize(LtcaData(11, 41, (bad,)), design)


# --- built-in LTCA data (conjugate, several pairs): §7.4-§7.6 on synthesized parameters -------


@pytest.fixture(scope="module")
def builtin_ltca(design: Design) -> LtcaData:
    from solver.ltca.builtin import generate_ltca

    return generate_ltca(design, [50.0, 300.0, 330.0])


def test_kinematic_ratio_of_synthesized_interfaces(builtin_ltca: LtcaData, design: Design) -> None:
    """§7.4: conjugate cells give λ_gz/λ_pz = N_g/N_p for every interface and roll angle
    (exactly with the torque-preserving closure; the central-axis closure is off by the spin
    components of the couple it drops, here < 1 %)."""
    for kind in ("single", "multi"):
        t = synthesize(builtin_ltca, design, model=kind, pinion_torque=300.0)  # type: ignore[arg-type]
        ratio = t.h_gear[..., 5][t.in_contact] / t.h_pinion[..., 5][t.in_contact]
        np.testing.assert_allclose(ratio, design.ratio, rtol=1e-9)
        m = t.mean()
        np.testing.assert_allclose(m.h_gear[:, 5] / m.h_pinion[:, 5], design.ratio, rtol=1e-9)
    central = synthesize(
        builtin_ltca,
        design,
        model="single",
        pinion_torque=300.0,
        options=SynthesisOptions(closure="centroid"),
    )
    ratio = central.h_gear[:, 0, 5] / central.h_pinion[:, 0, 5]
    assert 1e-4 < np.max(np.abs(ratio / design.ratio - 1)) < 1e-2


def test_te_conversion_is_consistent_between_pinion_and_gear(
    builtin_ltca: LtcaData, design: Design
) -> None:
    """§7.5: λ_gz Δθ_g = λ_pz Δθ_p with Δθ_p = (N_g/N_p) Δθ_g."""
    lc = builtin_ltca.load_case(300.0)
    t = synthesize(builtin_ltca, design, model="single", pinion_torque=300.0)
    dtheta_p = design.ratio * lc.te_loaded
    np.testing.assert_allclose(t.h_pinion[:, 0, 5] * dtheta_p, t.te_loaded[:, 0], rtol=1e-9)


def test_stiffness_periodic_shifted_pairs_and_contact_ratio(
    builtin_ltca: LtcaData, design: Design
) -> None:
    """§7.6: k(φ) periodic in Δφ; per-pair curves are Δφ-shifted copies of one engagement
    (the stitched reference curve is continuous); the contact ratio grows with torque."""
    multi = synthesize(builtin_ltca, design, model="multi", pinion_torque=300.0)
    single = synthesize(builtin_ltca, design, model="single", pinion_torque=300.0)
    phi = np.linspace(0.0, single.mesh_pitch, 50, endpoint=False)
    np.testing.assert_allclose(
        single.evaluate(phi + single.mesh_pitch).stiffness,
        single.evaluate(phi).stiffness,
        rtol=1e-10,
    )
    from solver.interpolation import reference_curve

    _psi, values, contact = reference_curve(multi)
    k = values["stiffness"][:, 0][contact]
    jumps = np.abs(np.diff(k))
    assert np.max(jumps) < 0.25 * np.max(k), "the stitched engagement must be continuous"
    light = synthesize(builtin_ltca, design, model="multi", pinion_torque=50.0)
    assert multi.contact_ratio > light.contact_ratio
    assert (
        single.mean().total_stiffness
        > synthesize(builtin_ltca, design, model="single", pinion_torque=50.0)
        .mean()
        .total_stiffness
    )


def _no_ease_off(design: Design) -> Design:
    data = design.model_dump()
    data["ease_off"] = {"profile_crowning": 0.0, "lead_crowning": 0.0}
    return Design.model_validate(data)


def test_secant_equals_incremental_for_linear_cells_at_a_fixed_contact_set(design: Design) -> None:
    """§7.6: linear cells and a fixed contact set of equal initial separation (no ease-off):
    secant = incremental stiffness."""
    from solver.ltca.builtin import generate_ltca

    flat = _no_ease_off(design)
    data = generate_ltca(flat, [300.0, 330.0])
    t = synthesize(data, flat, model="multi", pinion_torque=300.0)
    lc300, lc330 = data.load_case(300.0), data.load_case(330.0)
    same = np.array(
        [
            np.array_equal(
                lc300.cells.pair[lc300.cells.roll_index == k],
                lc330.cells.pair[lc330.cells.roll_index == k],
            )
            and (lc300.cells.roll_index == k).sum() == (lc330.cells.roll_index == k).sum()
            for k in range(lc300.n_roll)
        ]
    )
    assert same.any()
    assert t.stiffness_incremental is not None
    np.testing.assert_allclose(t.stiffness_incremental[same], t.stiffness_secant[same], rtol=1e-6)


def test_hertzian_cells_give_incremental_one_and_a_half_times_secant(design: Design) -> None:
    from solver.ltca.builtin import generate_ltca

    flat = _no_ease_off(design)
    data = generate_ltca(flat, [300.0, 300.3], contact_law="hertz", hertz_exponent=1.5)
    t = synthesize(data, flat, model="single", pinion_torque=300.0)
    a, b = data.load_cases
    same = np.array(
        [
            (a.cells.roll_index == k).sum() == (b.cells.roll_index == k).sum()
            for k in range(a.n_roll)
        ]
    )
    assert same.any() and t.stiffness_incremental is not None
    # fixed contact set, equal initial separation, f ∝ δ^1.5 → k_inc = 1.5 k_sec (to the
    # finite-difference step: 0.1 % in torque)
    np.testing.assert_allclose(
        t.stiffness_incremental[same, 0] / t.stiffness_secant[same, 0], 1.5, rtol=2e-3
    )


def test_coast_flank_single_point_uses_the_first_touching_pair(design: Design) -> None:
    from solver.ltca.builtin import generate_ltca

    coast = generate_ltca(design, [300.0], flank="coast")
    drive = generate_ltca(design, [300.0])
    opts = SynthesisOptions(flank="coast")
    kc = synthesize(coast, design, model="single", options=opts).mean().total_stiffness
    kd = synthesize(drive, design, model="single").mean().total_stiffness
    assert 0.5 < kc / kd < 2.0, (kc, kd)
