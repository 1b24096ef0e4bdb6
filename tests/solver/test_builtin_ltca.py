"""Built-in LTCA (solver.ltca.builtin): mesh geometry, conjugacy, load sharing, magnitudes.

Tiers: geometry against the reference construction of docs/formulation.md §6.2 and hand formulas;
invariants that hold to round-off (conjugacy, torque balance, periodicity); physics of the load
sharing (contact ratio grows with torque, secant vs incremental stiffness); magnitudes against the
bands of docs/formulation.md §6; input validation.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from solver.design import Design, parse_design
from solver.errors import SolverInputError
from solver.geometry import rotation_radius_z
from solver.ltca.builtin import (
    BuiltinGeometry,
    generate_ltca,
    load_case_summary,
    ltca_geometry,
)
from solver.ltca.data import COAST, DRIVE, LtcaData, LtcaLoadCase
from solver.reference import reference_design, reference_design_dict
from solver.synthesis import SynthesisOptions, synthesize

pytestmark = pytest.mark.physics

#: docs/formulation.md §6.2: mesh point and drive line of action of the reference construction.
REF_POINT = np.array([0.091105, 0.012804, 0.020])
REF_LOA = np.array([0.433904, 0.882777, 0.180090])
TORQUES = (50.0, 300.0, 1000.0)
VARIANTS = [("drive", "linear"), ("drive", "hertz"), ("coast", "linear"), ("coast", "hertz")]


def _design(**changes: Any) -> Design:
    """The reference design with top-level blocks updated (``geometry={...}`` merges)."""
    data = reference_design_dict()
    for block, values in changes.items():
        if isinstance(values, dict) and isinstance(data.get(block), dict):
            target = data[block]
            assert isinstance(target, dict)
            target.update(values)
        else:
            data[block] = values
    return parse_design(data)


def _spiral_bevel() -> Design:
    """An 11×41 spiral-bevel pair (E = 0) with consistent pitch cones (tan Γ = N_g/N_p)."""
    ratio, r_g, z_p = 41 / 11, 0.092, 0.020
    r_p = r_g / ratio
    data = reference_design_dict()
    geometry = data["geometry"]
    frames = data["frames"]
    assert isinstance(geometry, dict) and isinstance(frames, dict)
    geometry.update(hypoid_offset=0.0, gear_pitch_angle_deg=math.degrees(math.atan(ratio)),
                    pinion_mean_pitch_radius=r_p)
    frames["pinion"]["origin"] = [r_g + 0.045, 0.0, z_p + r_p]  # axis through the cone apex
    data.pop("mesh_constant")
    return parse_design(data)


def _pair_forces(lc: LtcaLoadCase) -> np.ndarray:
    """Σ f per (roll, pair), shape (n_roll, n_pairs), N."""
    out = np.zeros((lc.n_roll, lc.pairs.size))
    np.add.at(out, (lc.cells.roll_index, np.searchsorted(lc.pairs, lc.cells.pair)), lc.cells.force)
    return out


@pytest.fixture(scope="module")
def ref() -> Design:
    return reference_design()


@pytest.fixture(scope="module")
def geometry(ref: Design) -> BuiltinGeometry:
    return ltca_geometry(ref)


@pytest.fixture(scope="module", params=VARIANTS, ids=["-".join(v) for v in VARIANTS])
def variant(request: pytest.FixtureRequest, ref: Design) -> tuple[str, LtcaData]:
    flank, law = request.param
    return flank, generate_ltca(ref, TORQUES, flank=flank, contact_law=law)


# ---------------------------------------------------------------------------------------------
# Mesh geometry


def test_mean_point_reproduces_the_reference_construction(ref: Design,
                                                          geometry: BuiltinGeometry) -> None:
    p = geometry.mean_point
    assert np.linalg.norm(p - REF_POINT) < 1e-4          # within 0.1 mm of docs/formulation.md §6.2
    assert math.hypot(p[0], p[1]) == pytest.approx(ref.geometry.gear_mean_pitch_radius, rel=1e-12)
    o_p, z_p = ref.frames.pinion.origin_array, ref.frames.pinion.axes[:, 2]
    d = p - o_p
    radius = np.linalg.norm(d - (d @ z_p) * z_p)
    assert radius == pytest.approx(ref.geometry.pinion_mean_pitch_radius, rel=1e-12)
    angle = math.degrees(math.acos(min(1.0, float(geometry.line_of_action @ REF_LOA))))
    assert angle < 0.05
    assert geometry.conjugacy_correction < 1e-12         # the drive n₀ is conjugate at P
    assert geometry.lambda_gz / geometry.lambda_pz == pytest.approx(ref.ratio, rel=1e-12)
    # docs/formulation.md §6.2 h_p[5]
    assert geometry.lambda_pz == pytest.approx(0.020087, rel=2e-3)


def test_derived_blank_numbers_follow_the_stated_formulas(ref: Design,
                                                          geometry: BuiltinGeometry) -> None:
    geo = ref.geometry
    beta, alpha = math.radians(30.0), math.radians(20.0)
    m_mn = 2 * geo.gear_mean_pitch_radius * math.cos(beta) / ref.teeth.gear
    assert geometry.mean_normal_module == pytest.approx(m_mn, rel=1e-14)
    assert geometry.working_depth == pytest.approx(2 * m_mn, rel=1e-14)
    assert math.cos(geometry.pinion_spiral_angle) == pytest.approx(
        ref.teeth.pinion * m_mn / (2 * geo.pinion_mean_pitch_radius), rel=1e-12)
    assert math.sin(geometry.base_spiral_angle) == pytest.approx(
        math.cos(alpha) * math.sin(beta), rel=1e-12)
    assert geometry.contact_ratio_face == pytest.approx(
        geo.face_width * math.sin(beta) / (math.pi * m_mn), rel=1e-12)
    z_g = ref.teeth.gear / (math.cos(math.radians(72.0)) * math.cos(beta) ** 3)
    assert geometry.virtual_teeth[1] == pytest.approx(z_g, rel=1e-12)
    # Normal-section virtual spur pair with addenda m_mn: path of contact and ε_α by hand.
    r1, r2 = (0.5 * z * m_mn for z in geometry.virtual_teeth)
    path = sum(math.sqrt((r + m_mn) ** 2 - (r * math.cos(alpha)) ** 2) for r in (r1, r2))
    eps_a = (path - (r1 + r2) * math.sin(alpha)) / (math.pi * m_mn * math.cos(alpha))
    assert geometry.contact_ratio_profile == pytest.approx(eps_a, rel=1e-12)
    assert 2.8 < geometry.contact_ratio_total < 3.3      # "≈ 3" for the reference
    assert geometry.path_length == pytest.approx(eps_a * geometry.base_pitch, rel=1e-12)
    # ISO 6336-1: q' = C1 + C2/z_n1 + C3/z_n2, c' = 0.8 cos β / q' in N/(mm·µm).
    q = 0.04723 + 0.15551 / geometry.virtual_teeth[0] + 0.25791 / geometry.virtual_teeth[1]
    assert geometry.stiffness_per_length == pytest.approx(0.8 * math.cos(beta) / q * 1e9, rel=1e-12)
    assert 10e9 < geometry.stiffness_per_length < 15e9


def test_zone_directions_are_consistent(geometry: BuiltinGeometry) -> None:
    n0, path, face, line = (geometry.nominal_normal, geometry.path_direction,
                            geometry.face_direction, geometry.contact_line_direction)
    for v in (n0, path, face, line):
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-14)
    assert abs(line @ n0) < 1e-14                        # contact lines lie in the tooth tangent
    assert abs(path @ face) < 1e-14                      # the zone is a rectangle
    assert abs(np.linalg.det(np.stack([n0, path, face]))) < 1e-14   # n₀ in the plane of action
    assert path @ n0 == pytest.approx(math.cos(geometry.base_spiral_angle), rel=1e-12)


def test_spiral_bevel_limit_needs_no_conjugacy_correction() -> None:
    """E = 0: both rules find the rolling pitch point, and the plane-of-action cells of n₀ are
    conjugate as they stand (the relative motion is a rotation about the pitch element)."""
    design = _spiral_bevel()
    for flank in ("drive", "coast"):
        a = ltca_geometry(design, flank=flank)
        b = ltca_geometry(design, flank=flank, mean_point="tangent")
        np.testing.assert_allclose(a.mean_point, [0.092, 0.0, 0.020], atol=1e-12)
        np.testing.assert_allclose(b.mean_point, a.mean_point, atol=1e-12)
        assert a.pitch_tangency_defect < 1e-9
        data = generate_ltca(design, [300.0], flank=flank)
        cells = data.load_cases[0].cells
        turn = np.linalg.norm(np.cross(cells.normal, a.nominal_normal), axis=1)
        assert turn.max() < 1e-12


def test_coast_mean_point_is_conjugate_for_the_coast_normal(ref: Design) -> None:
    coast = ltca_geometry(ref, flank="coast")
    assert coast.conjugacy_correction < 1e-12
    assert coast.lambda_pz < 0 and coast.lambda_gz < 0   # the force on the gear opposes rotation
    assert coast.lambda_gz / coast.lambda_pz == pytest.approx(ref.ratio, rel=1e-12)


def test_pressure_component_toward_gear_reverses_the_separating_term(ref: Design) -> None:
    g = ltca_geometry(ref, pressure_component="toward_gear")
    sin_alpha = math.sin(math.radians(20))
    assert g.nominal_normal @ g.pitch_normal == pytest.approx(-sin_alpha, rel=1e-12)
    data = generate_ltca(ref, [300.0], pressure_component="toward_gear")
    c = data.load_cases[0].cells
    lam_g = rotation_radius_z(c.position, c.normal, ref.frames.gear.origin_array,
                              ref.frames.gear.z)
    assert np.all(lam_g > 0)


# ---------------------------------------------------------------------------------------------
# Invariants of the generated cells


def test_cells_are_unit_conjugate_and_oriented(ref: Design, variant: tuple[str, LtcaData]) -> None:
    flank, data = variant
    fp, fg = ref.frames.pinion, ref.frames.gear
    for lc in data.load_cases:
        c = lc.cells
        np.testing.assert_allclose(np.linalg.norm(c.normal, axis=1), 1.0, rtol=0, atol=1e-14)
        lam_p = rotation_radius_z(c.position, c.normal, fp.origin_array, fp.z)
        lam_g = rotation_radius_z(c.position, c.normal, fg.origin_array, fg.z)
        np.testing.assert_allclose(lam_g / lam_p, ref.ratio, rtol=1e-9, atol=0)
        v_rel = (np.cross(fg.z, c.position - fg.origin_array)
                 - ref.ratio * np.cross(fp.z, c.position - fp.origin_array))
        cos = np.sum(c.normal * v_rel, axis=1) / np.linalg.norm(v_rel, axis=1)
        assert np.max(np.abs(cos)) < 1e-12
        sign = 1.0 if flank == "drive" else -1.0
        assert np.all(sign * lam_g > 0)                    # per cell, so per pair too
        assert np.all(c.flank == (DRIVE if flank == "drive" else COAST))
        assert np.all(c.force > 0)
        assert sign * lc.pinion_torque > 0


def test_torque_balance_at_every_roll(ref: Design, variant: tuple[str, LtcaData]) -> None:
    _, data = variant
    fp = ref.frames.pinion
    for lc in data.load_cases:
        c = lc.cells
        torque = c.force * rotation_radius_z(c.position, c.normal, fp.origin_array, fp.z)
        per_roll = np.bincount(c.roll_index, weights=torque, minlength=lc.n_roll)
        np.testing.assert_allclose(per_roll, lc.pinion_torque, rtol=1e-9)


def test_load_cases_ascend_in_signed_torque(variant: tuple[str, LtcaData]) -> None:
    flank, data = variant
    torques = [lc.pinion_torque for lc in data.load_cases]
    expected = sorted(TORQUES) if flank == "drive" else sorted(-t for t in TORQUES)
    assert torques == expected


def test_unloaded_te_is_the_first_touch_of_each_pair(ref: Design,
                                                      variant: tuple[str, LtcaData]) -> None:
    flank, data = variant
    sign = 1.0 if flank == "drive" else -1.0
    for lc in data.load_cases:
        forces = _pair_forces(lc)
        assert np.array_equal(np.isfinite(lc.te_unloaded), forces > 0)
        # a loaded pair touched before the loaded TE was reached
        assert np.all(sign * (lc.te_loaded[:, None] - lc.te_unloaded)[forces > 0] > 0)
        # at φ = 0 pair 0's contact line runs through the zone centre, where g = 0
        j0 = int(np.searchsorted(lc.pairs, 0))
        assert lc.te_unloaded[0, j0] == pytest.approx(0.0, abs=1e-15)


def test_one_pitch_later_pair_j_takes_the_state_of_pair_j_minus_1(ref: Design) -> None:
    base = generate_ltca(ref, [300.0]).load_cases[0]
    shifted = generate_ltca(ref, [300.0], roll_phase=ref.mesh_pitch).load_cases[0]
    np.testing.assert_allclose(shifted.te_loaded, base.te_loaded, rtol=1e-12)
    np.testing.assert_array_equal(shifted.pairs, base.pairs + 1)
    np.testing.assert_array_equal(shifted.cells.pair, base.cells.pair + 1)
    np.testing.assert_allclose(shifted.cells.force, base.cells.force, rtol=1e-9)
    np.testing.assert_allclose(shifted.cells.position, base.cells.position, rtol=0, atol=1e-15)
    np.testing.assert_allclose(shifted.te_unloaded, base.te_unloaded, rtol=1e-9, atol=1e-18)


def test_half_grid_phase_reproduces_the_odd_rolls(ref: Design) -> None:
    fine = generate_ltca(ref, [300.0], n_roll=24).load_cases[0]
    odd = generate_ltca(ref, [300.0], n_roll=12,
                        roll_phase=ref.mesh_pitch / 24).load_cases[0]
    np.testing.assert_allclose(odd.roll_angles, fine.roll_angles[1::2], rtol=1e-14)
    np.testing.assert_allclose(odd.te_loaded, fine.te_loaded[1::2], rtol=1e-12)


def test_stitched_reference_pair_curve_is_continuous(ref: Design) -> None:
    """Pair j at roll k is the reference pair at step k − j n_roll: the stitched engagement is one
    contiguous window, and its force curve has no jumps where the labels change."""
    lc = generate_ltca(ref, [300.0]).load_cases[0]
    forces = _pair_forces(lc)
    steps, values = [], []
    for col, j in enumerate(lc.pairs.tolist()):
        for k in np.flatnonzero(forces[:, col] > 0).tolist():
            steps.append(k - j * lc.n_roll)
            values.append(forces[k, col])
    order = np.argsort(steps)
    steps_sorted, curve = np.asarray(steps)[order], np.asarray(values)[order]
    assert np.all(np.diff(steps_sorted) == 1)
    assert np.max(np.abs(np.diff(curve, 2))) < 0.03 * curve.max()
    window = steps_sorted.size / lc.n_roll                # engagement length, pitches
    assert 2.0 < window < ltca_geometry(ref).contact_ratio_total


def test_totals_are_periodic(ref: Design) -> None:
    lc = generate_ltca(ref, [300.0], n_roll=12).load_cases[0]
    end = generate_ltca(ref, [300.0], n_roll=12, roll_phase=ref.mesh_pitch).load_cases[0]
    assert end.te_loaded[0] == pytest.approx(lc.te_loaded[0], rel=1e-12)
    total = np.bincount(lc.cells.roll_index, weights=lc.cells.force)
    total_end = np.bincount(end.cells.roll_index, weights=end.cells.force)
    np.testing.assert_allclose(total_end, total, rtol=1e-9)


def test_cells_lie_on_contact_lines_inside_the_zone(ref: Design,
                                                    geometry: BuiltinGeometry) -> None:
    lc = generate_ltca(ref, [1000.0]).load_cases[0]
    d = lc.cells.position - geometry.mean_point
    xi, eta = d @ geometry.path_direction, d @ geometry.face_direction
    assert np.max(np.abs(d @ np.cross(geometry.path_direction, geometry.face_direction))) < 1e-15
    assert np.max(np.abs(xi)) <= 0.5 * geometry.path_length * (1 + 1e-12)
    assert np.max(np.abs(eta)) <= 0.5 * geometry.face_width * (1 + 1e-12)
    groups = np.unique(np.stack([lc.cells.roll_index, lc.cells.pair], axis=1), axis=0)
    for k, j in groups.tolist():
        group = lc.cells.position[(lc.cells.roll_index == k) & (lc.cells.pair == j)]
        if len(group) > 1:                                  # collinear along the line direction
            off = np.cross(group - group[0], geometry.contact_line_direction)
            assert np.max(np.linalg.norm(off, axis=1)) < 1e-15


def test_ease_off_is_a_separation_linear_in_its_amplitude() -> None:
    """Scaling both crowning amplitudes and the torque by s scales every TE by s (linear law),
    and the separation only delays contact: every first touch is at a gear lag ≥ 0."""
    base = _design()
    double = _design(ease_off={"profile_crowning": 60e-6, "lead_crowning": 20e-6})
    a = generate_ltca(base, [150.0]).load_cases[0]
    b = generate_ltca(double, [300.0]).load_cases[0]
    np.testing.assert_allclose(b.te_loaded, 2 * a.te_loaded, rtol=1e-9)
    np.testing.assert_allclose(b.te_unloaded, 2 * a.te_unloaded, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(b.cells.force, 2 * a.cells.force, rtol=1e-9)
    assert np.nanmin(a.te_unloaded) >= 0.0


def test_stiffness_scales_with_youngs_modulus() -> None:
    steel = ltca_geometry(_design())
    soft = ltca_geometry(_design(material={"youngs_modulus": 103e9, "poisson_ratio": 0.3}))
    assert soft.stiffness_per_length == pytest.approx(0.5 * steel.stiffness_per_length, rel=1e-12)


def test_hertz_band_matches_the_durability_test_vector() -> None:
    """docs/durability.md §10 T5: w = 1000 N/mm, R' = 15 mm, steel → b_H = 0.411 mm,
    p0 = 1550 MPa."""
    from solver.ltca.builtin import _hertz_area

    design = _design()
    length = np.array([1e-3])
    area = _hertz_area(design, np.array([1000.0]), length, np.array([15e-3]))
    half_width = area[0] / (2 * length[0])
    assert half_width == pytest.approx(0.411e-3, rel=2e-3)
    assert 4 / math.pi * 1000.0 / area[0] == pytest.approx(1550e6, rel=2e-3)


@pytest.mark.parametrize("flank", ["drive", "coast"])
def test_curvature_follows_the_pinion_from_root_to_tip(flank: str) -> None:
    """R' at P is the virtual pitch-point value; on drive contact runs up the driving pinion
    (ρ_p, hence R', grows with roll), on coast down it."""
    from solver.ltca.builtin import _curvature_radius

    g = ltca_geometry(_design(), flank=flank)  # type: ignore[arg-type]
    alpha = math.radians(20.0)
    r1, r2 = g.virtual_pitch_radii
    xi = np.array([-5e-3, 0.0, 5e-3])
    radius = _curvature_radius(g, xi, alpha)
    assert radius[1] == pytest.approx(math.sin(alpha) * r1 * r2 / (r1 + r2), rel=1e-12)
    assert (radius[2] > radius[0]) == (flank == "drive")


# ---------------------------------------------------------------------------------------------
# Load sharing and stiffness


def test_several_pairs_share_the_load_at_every_roll(ref: Design) -> None:
    lc = generate_ltca(ref, [300.0]).load_cases[0]
    assert np.all(np.sum(_pair_forces(lc) > 0, axis=1) >= 2)


def test_loaded_contact_ratio_grows_with_torque(ref: Design,
                                                variant: tuple[str, LtcaData]) -> None:
    _, data = variant
    cases = sorted(data.load_cases, key=lambda lc: abs(lc.pinion_torque))
    summaries = [load_case_summary(ref, lc) for lc in cases]
    weighted = [s.contact_ratio for s in summaries]
    counts = [s.pairs_in_contact for s in summaries]
    assert weighted[0] < weighted[1] < weighted[2]
    assert counts[0] <= counts[1] <= counts[2]
    assert counts[2] <= math.ceil(ltca_geometry(ref).contact_ratio_total)


def test_magnitudes_are_realistic(ref: Design) -> None:
    data = generate_ltca(ref, TORQUES)
    summaries = {lc.pinion_torque: load_case_summary(ref, lc) for lc in data.load_cases}
    for s in summaries.values():
        assert 1e8 < s.stiffness_mean < 1e9               # docs/formulation.md §6: 1e8–1e9 N/m
        assert 0 < s.te_peak_to_peak < 1e-4                # tens of µrad
    nominal = summaries[300.0]
    assert 10e-6 < nominal.compression_mean < 60e-6       # "a few tens of µm" (ref: 49.8 µm)
    assert 0.5e9 < 4 / math.pi * nominal.pressure_max < 2.5e9   # Hertz p0, docs/formulation.md §6.1
    stiffness = [summaries[t].stiffness_mean for t in TORQUES]
    assert stiffness[0] < stiffness[1] < stiffness[2]  # load-stiffening


def test_summary_stiffness_equals_mesh_synthesis(ref: Design) -> None:
    data = generate_ltca(ref, [300.0])
    table = synthesize(data, ref, model="single")
    summary = load_case_summary(ref, data.load_cases[0])
    assert summary.stiffness_mean == pytest.approx(float(table.stiffness_secant.mean()), rel=1e-12)


@pytest.mark.parametrize(("law", "ratio"), [("linear", 1.0), ("hertz", 1.5)])
def test_incremental_over_secant_at_a_fixed_contact_set(law: str, ratio: float) -> None:
    """Without ease-off every cell of the zone touches at once, so the contact set cannot change
    with torque: k_inc = k_sec for linear cells and k_inc = γ k_sec for f ∝ δ^γ."""
    design = _design(ease_off={"profile_crowning": 0.0, "lead_crowning": 0.0})
    data = generate_ltca(design, [300.0, 300.3], contact_law=law)   # type: ignore[arg-type]
    table = synthesize(data, design, model="single", pinion_torque=300.0,
                       options=SynthesisOptions(stiffness="incremental"))
    assert table.stiffness_incremental is not None
    np.testing.assert_allclose(table.stiffness_incremental / table.stiffness_secant, ratio,
                               rtol=1e-9 if law == "linear" else 1e-3)


def test_ease_off_makes_the_mesh_load_stiffening(ref: Design) -> None:
    """With crowning the contact set grows with torque: the torque–approach curve is convex, so the
    incremental stiffness exceeds the secant one."""
    data = generate_ltca(ref, [300.0, 303.0])
    table = synthesize(data, ref, model="single", pinion_torque=300.0,
                       options=SynthesisOptions(stiffness="incremental"))
    assert table.stiffness_incremental is not None
    assert np.all(table.stiffness_incremental > 1.05 * table.stiffness_secant)


def test_hertz_law_with_unit_exponent_is_the_linear_law(ref: Design) -> None:
    linear = generate_ltca(ref, [300.0]).load_cases[0]
    unit = generate_ltca(ref, [300.0], contact_law="hertz", hertz_exponent=1.0).load_cases[0]
    np.testing.assert_allclose(unit.te_loaded, linear.te_loaded, rtol=1e-12)
    np.testing.assert_allclose(unit.cells.force, linear.cells.force, rtol=1e-9)


def test_cell_pressure_follows_hertz_line_contact() -> None:
    """At a fixed contact set f ∝ T, and the Hertz band width ∝ √f, so f/area ∝ √T."""
    design = _design(ease_off={"profile_crowning": 0.0, "lead_crowning": 0.0})
    low, high = generate_ltca(design, [100.0, 400.0]).load_cases
    assert low.cells.area is not None and high.cells.area is not None
    p_low = low.cells.force / low.cells.area
    p_high = high.cells.force / high.cells.area
    np.testing.assert_allclose(p_high / p_low, 2.0, rtol=1e-9)


# ---------------------------------------------------------------------------------------------
# Contract and input validation


def test_output_passes_the_format_validator(ref: Design, variant: tuple[str, LtcaData]) -> None:
    from solver.ltca.format import validate

    _, data = variant
    assert validate(data, ref) == []


def test_provenance_names_the_tool_and_settings(ref: Design) -> None:
    data = generate_ltca(ref, [300.0], source_notes="study 7")
    assert data.source.tool == "hypodyn-builtin-ltca"
    assert "linear" in data.source.notes and data.source.notes.endswith("study 7")
    assert (data.teeth_pinion, data.teeth_gear) == (11, 41)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"pinion_torques": [0.0]}, "pinion_torques"),
    ({"pinion_torques": [-300.0]}, "pinion_torques"),
    ({"pinion_torques": []}, "pinion_torques"),
    ({"pinion_torques": [300.0, 300.0]}, "pinion_torques"),
    ({"n_roll": 3}, "n_roll"),
    ({"n_roll": 12.0}, "n_roll"),
    ({"cells_per_line": 0}, "cells_per_line"),
    ({"contact_law": "quadratic"}, "contact_law"),
    ({"hertz_exponent": 0.5}, "hertz_exponent"),
    ({"hertz_reference_approach": 0.0}, "hertz_reference_approach"),
    ({"flank": "both"}, "flank"),
    ({"mean_point": "nearest"}, "mean_point"),
    ({"pressure_component": "up"}, "pressure_component"),
    ({"roll_phase": math.nan}, "roll_phase"),
])
def test_bad_options_raise_naming_the_parameter(ref: Design, kwargs: dict[str, Any],
                                                match: str) -> None:
    args = {"pinion_torques": [300.0], **kwargs}
    with pytest.raises(SolverInputError, match=match):
        generate_ltca(ref, **args)


def test_pinion_axis_out_of_reach_raises_naming_the_geometry() -> None:
    far = _design(frames={"pinion": {"origin": [0.136, 0.3, 0.045], "x": [0, 1, 0],
                                     "y": [0, 0, 1], "z": [1, 0, 0]},
                          "gear": {"origin": [0, 0, 0], "x": [1, 0, 0], "y": [0, 1, 0],
                                   "z": [0, 0, 1]}},
                  geometry={"hypoid_offset": 0.3})
    with pytest.raises(SolverInputError, match=r"no mean contact point.*pinion_mean_pitch_radius"):
        generate_ltca(far, [300.0])


@pytest.mark.parametrize(("geometry", "match"), [
    ({"hypoid_offset": 0.04}, "hypoid_offset"),
    ({"shaft_angle_deg": 80.0}, "shaft_angle_deg"),
    ({"pinion_mean_pitch_radius": 0.02}, "pinion_mean_pitch_radius"),
])
def test_blank_inconsistent_with_frames_raises(geometry: dict[str, float], match: str) -> None:
    with pytest.raises(SolverInputError, match=match):
        ltca_geometry(_design(geometry=geometry))


def test_tangent_rule_on_the_reference_reports_the_non_conjugate_normal(ref: Design) -> None:
    """The reference blank is not a tangent-pitch-cone design: at the tangency point n₀ is ~38°
    from conjugate, which the generator refuses rather than bend the normals that far."""
    with pytest.raises(SolverInputError, match="from conjugate at the mean point"):
        ltca_geometry(ref, mean_point="tangent")
