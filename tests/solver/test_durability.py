"""Durability library (solver.durability): the checked test vectors of docs/durability.md §10
(T1–T5, T9, T10, T13 only; T6–T8, T11 and everything §10 marks unverified are not oracles),
invariants, and end-to-end chains on a real NLTV result of the reference design."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from solver.design import Design
from solver.durability import (
    CycleSpectrum,
    DutyCycle,
    DutyPoint,
    KvPoint,
    SimulatedPoint,
    SNCurve,
    StressFactors,
    concatenate,
    contact_stress,
    count_cycles,
    count_pass_train,
    default_duty,
    durability_study,
    duty_from_mapping,
    duty_from_time_shares,
    dynamic_factor,
    dynamic_factor_map,
    effective_modulus,
    equivalent_load,
    equivalent_torque,
    flank_force,
    hertz_line_contact,
    iso_case_carburized,
    life_blocks,
    load_distribution,
    material_from_mapping,
    mesh_kinematics,
    miner_damage,
    reference_stress_factors,
    root_stress,
    safety_factor,
    stress_factors_from_mapping,
    tooth_contact_loss,
    tooth_damage,
    tooth_spectra,
    tooth_wear,
    torque_exponent,
)
from solver.durability.wear import archard_wear_depth, archard_wear_per_pass
from solver.errors import SolverInputError
from solver.nltv.history import ToothForceHistory

pytestmark = pytest.mark.physics

#: ASTM E1049-85 example history (docs/durability.md §2, T1/T2).
ASTM = [-2.0, 1.0, -3.0, 5.0, -1.0, 3.0, -4.0, 4.0, -2.0]
#: Mesh frequencies of the chain checks, Hz (pinion 2727, 9545 rpm).
CHAIN_FREQUENCIES = (500.0, 1750.0)
HOUR = 3600.0


def _pulse(peak: float, n: int = 9, ripple: float = 0.0) -> np.ndarray:
    """Half-sine pass from 0 to ``peak`` and back to exactly 0, optional in-pass ripple."""
    x = np.linspace(0.0, np.pi, n)
    y = peak * np.sin(x) * (1.0 + ripple * np.sin(6.0 * x))
    y[0] = y[-1] = 0.0
    return y


def _assert_same_counts(a: CycleSpectrum, b: CycleSpectrum) -> None:
    np.testing.assert_allclose(np.array(a.range_counts()), np.array(b.range_counts()), rtol=1e-14)


# --------------------------------------------------------------------------------------------
# Cycle counting: T1, T2, T3
# --------------------------------------------------------------------------------------------


def test_t1_astm_half_cycles_match_the_rainflow_package() -> None:
    import rainflow
    expected = [(3.0, 0.5), (4.0, 1.5), (6.0, 0.5), (8.0, 1.0), (9.0, 0.5)]
    assert count_cycles(ASTM).range_counts() == expected
    assert rainflow.count_cycles(ASTM) == expected


def test_t1_cycles_keep_valley_peak_and_mean() -> None:
    s = count_cycles(ASTM)
    np.testing.assert_array_equal(s.range, s.peak - s.valley)
    np.testing.assert_array_equal(s.mean, 0.5 * (s.peak + s.valley))
    assert s.total_count == pytest.approx(4.0, rel=1e-15)
    assert s.residue == "half"


def test_t2_periodic_residue_closes_every_cycle_like_fatpack() -> None:
    s = count_cycles(ASTM, residue="periodic")
    assert s.range_counts() == [(3.0, 1.0), (4.0, 1.0), (7.0, 1.0), (9.0, 1.0)]
    import fatpack
    fine = np.sort(fatpack.find_rainflow_ranges(np.array(ASTM), k=100000))
    np.testing.assert_allclose(fine, [3.0, 4.0, 7.0, 9.0], atol=14.0 / 1e5)
    coarse = np.sort(fatpack.find_rainflow_ranges(np.array(ASTM), k=64))
    np.testing.assert_allclose(coarse, [3.094, 4.078, 7.031, 9.0], atol=5e-4)


def test_t3_pulse_train_gives_one_cycle_per_pass_with_range_equal_to_peak() -> None:
    peaks = [1000.0, 1200.0, 900.0, 1100.0, 1000.0]
    s = count_pass_train([_pulse(p) for p in peaks])
    assert s.range_counts() == [(900.0, 1.0), (1000.0, 2.0), (1100.0, 1.0), (1200.0, 1.0)]
    np.testing.assert_array_equal(s.valley, 0.0)
    import fatpack
    ranges = np.sort(
        fatpack.find_rainflow_ranges(np.concatenate([_pulse(p) for p in peaks]), k=2000)
    )
    np.testing.assert_allclose(ranges, sorted(peaks), atol=1200.0 / 2000)


def test_pass_train_with_ripple_is_the_union_of_its_passes() -> None:
    passes = [_pulse(1000.0, 41, 0.1), _pulse(1200.0, 41, 0.1), _pulse(800.0, 41, 0.05)]
    train = count_pass_train(passes)
    single = [count_cycles(p) for p in passes]
    assert train.total_count == pytest.approx(sum(c.total_count for c in single), rel=1e-15)
    _assert_same_counts(train, concatenate(single))
    main = train.valley == 0.0
    assert float(np.sum(train.count[main])) == pytest.approx(3.0, rel=1e-15)
    assert train.total_count > 3.0  # the ripple adds sub-cycles
    periodic = count_pass_train(passes, residue="periodic")
    _assert_same_counts(periodic, train)


def test_monotone_stress_maps_commute_with_counting() -> None:
    rng = np.random.default_rng(6)
    force = np.abs(rng.normal(1000.0, 400.0, 200))
    c_h = 8.4e6
    mapped = count_cycles(force).mapped(lambda f: contact_stress(f, c_h), "Pa")
    direct = count_cycles(contact_stress(force, c_h), unit="Pa")
    np.testing.assert_allclose(np.sort(mapped.range), np.sort(direct.range), rtol=1e-12)


# --------------------------------------------------------------------------------------------
# LDD / LRD: T4
# --------------------------------------------------------------------------------------------


def test_t4_load_revolution_distribution() -> None:
    d = load_distribution([200.0], [3000.0], [10.0], [-100.0, 0.0, 100.0, 300.0], ratio=3.727)
    np.testing.assert_array_equal(d.duration, [0.0, 0.0, 10.0])
    np.testing.assert_array_equal(d.pinion_revolutions, [0.0, 0.0, 500.0])
    assert round(float(d.gear_revolutions[2]), 1) == 134.2
    assert d.duration_outside == 0.0


def test_ldd_signed_bins_and_outside_time() -> None:
    d = load_distribution(
        [-50.0, 150.0, 250.0, 900.0],
        [1000.0, 2000.0, 3000.0, 3000.0],
        2.0,
        [-100, 0, 200, 400],
        ratio=2.0,
    )
    np.testing.assert_array_equal(d.duration, [2.0, 2.0, 2.0])
    np.testing.assert_allclose(d.pinion_revolutions, [1000 / 30, 2000 / 30, 100.0], rtol=1e-15)
    assert d.duration_outside == 2.0


# --------------------------------------------------------------------------------------------
# Stress: T5 and scaling
# --------------------------------------------------------------------------------------------


def test_t5_hertz_line_contact() -> None:
    e_star = effective_modulus(206e9, 0.3, 206e9, 0.3)
    assert round(e_star / 1e6) == 113187
    h = hertz_line_contact(1.0e6, 0.015, e_star)  # 1000 N/mm, R' = 15 mm
    assert round(h.half_width * 1e3, 3) == 0.411
    assert round(h.max_pressure / 1e6) == 1550
    assert 2 * 1.0e6 / (math.pi * h.half_width) == pytest.approx(h.max_pressure, rel=1e-14)
    assert h.mean_pressure == pytest.approx(math.pi / 4 * h.max_pressure, rel=1e-15)


def test_stress_scaling_is_linear_for_bending_and_square_root_for_contact() -> None:
    assert root_stress(2000.0, 3.0e4) / root_stress(1000.0, 3.0e4) == pytest.approx(2.0, rel=1e-15)
    ratio = contact_stress(2000.0, 8e6) / contact_stress(1000.0, 8e6)
    assert ratio == pytest.approx(math.sqrt(2.0), rel=1e-15)


def test_reference_factors_follow_the_documented_formula(design: Design) -> None:
    from solver.ltca.builtin import ltca_geometry

    g = ltca_geometry(design)
    f = reference_stress_factors(design, "pinion", "drive")
    alpha = math.radians(design.geometry.normal_pressure_angle_drive_deg)
    c_f = (
        4.4
        * math.cos(alpha)
        * math.cos(g.pinion_spiral_angle)
        / (g.face_width * g.mean_normal_module)
    )
    assert f.bending == pytest.approx(c_f, rel=1e-14)
    rho = [r * math.sin(alpha) for r in g.virtual_pitch_radii]
    r_rel = rho[0] * rho[1] / (rho[0] + rho[1])
    length = g.face_width / math.cos(g.base_spiral_angle)
    # c_H √F equals the Hertz p0 of the load spread over the contact line
    p0 = hertz_line_contact(9000.0 / length, r_rel, effective_modulus(206e9, 0.3, 206e9, 0.3))
    assert float(contact_stress(9000.0, f.contact)) == pytest.approx(p0.max_pressure, rel=1e-12)
    gear = reference_stress_factors(design, "gear", "drive")
    assert gear.contact == f.contact and gear.bending != f.bending


def test_stress_path_takes_no_dynamic_factor() -> None:
    import inspect

    from solver.durability import stress

    for fn in (
        stress.root_stress,
        stress.contact_stress,
        stress.stress_spectrum,
        stress.reference_stress_factors,
    ):
        assert not any(
            "kv" in p.lower() or "dynamic" in p.lower() for p in inspect.signature(fn).parameters
        )


# --------------------------------------------------------------------------------------------
# S-N, Miner, safety factor, T_eq: T9, T10
# --------------------------------------------------------------------------------------------

T9_CURVE = SNCurve(knee_stress=500e6, knee_cycles=3e6, slope=8.7378, miner="elementary")
T9_SPECTRUM = CycleSpectrum([0.0, 0.0], [600e6, 700e6], [1e5, 2e4], unit="Pa")


def test_t9_miner_damage_life_and_cycles() -> None:
    n = T9_CURVE.cycles_to_failure([600e6, 700e6])
    assert f"{n[0]:.4g}" == "6.099e+05" and f"{n[1]:.4g}" == "1.586e+05"
    d = miner_damage(T9_SPECTRUM, T9_CURVE)
    assert round(d, 4) == 0.2901
    assert round(life_blocks(d), 2) == 3.45


def test_t9_matches_fatpack_linear_endurance_curve() -> None:
    import fatpack
    curve = fatpack.LinearEnduranceCurve(500.0)
    curve.Nc, curve.m = 3e6, 8.738
    ours = miner_damage(T9_SPECTRUM, replace(T9_CURVE, slope=8.738))
    assert round(curve.find_miner_sum(np.array([[600.0, 1e5], [700.0, 2e4]])), 5) == 0.29009
    assert ours == pytest.approx(
        curve.find_miner_sum(np.array([[600.0, 1e5], [700.0, 2e4]])), rel=1e-12
    )


def test_t9_safety_factor_closed_form_and_rerun() -> None:
    s = safety_factor(T9_SPECTRUM, T9_CURVE)
    assert round(s, 4) == 1.1522
    assert s == pytest.approx(miner_damage(T9_SPECTRUM, T9_CURVE) ** (-1 / 8.7378), rel=1e-13)
    scaled = CycleSpectrum([0.0, 0.0], [600e6 * s, 700e6 * s], [1e5, 2e4], unit="Pa")
    assert miner_damage(scaled, T9_CURVE) == pytest.approx(1.0, rel=1e-12)


def test_t9_knee_variants_below_the_knee() -> None:
    base = dict(knee_stress=500e6, knee_cycles=3e6, slope=8.7378)
    assert math.isinf(float(SNCurve(**base, miner="original").cycles_to_failure(450e6)))
    assert (
        f"{float(SNCurve(**base, miner='elementary').cycles_to_failure(450e6)):.3g}" == "7.53e+06"
    )
    haibach = SNCurve(**base, miner="haibach")
    assert round(haibach.slope_low, 2) == 16.48
    assert f"{float(haibach.cycles_to_failure(450e6)):.3g}" == "1.7e+07"


def test_safety_factor_across_the_knee_solves_the_damage_equation() -> None:
    curve = SNCurve(500e6, 3e6, 8.7378, miner="haibach")
    spectrum = CycleSpectrum(np.zeros(3), [300e6, 450e6, 650e6], [1e7, 1e6, 1e4], unit="Pa")
    for repeats in (1.0, 37.0, 1e4):
        s = safety_factor(spectrum, curve, repeats=repeats, critical_damage=0.5)
        scaled = CycleSpectrum(spectrum.valley, spectrum.peak * s, spectrum.count, unit="Pa")
        assert repeats * miner_damage(scaled, curve) == pytest.approx(0.5, rel=1e-10)
    original = replace(curve, miner="original")
    low = CycleSpectrum([0.0], [300e6], [10.0], unit="Pa")
    assert miner_damage(low, original) == 0.0
    s = safety_factor(low, original, repeats=1.0)
    assert s * 300e6 == pytest.approx(500e6 * (3e6 / 10.0) ** (1 / 8.7378), rel=1e-9)


def test_t10_equivalent_torque() -> None:
    assert round(equivalent_load([100.0, 200.0], [1e6, 1e6], 8.7378), 1) == 184.8


def test_equivalent_torque_exponents_are_stated_from_the_curves() -> None:
    m = iso_case_carburized()
    assert torque_exponent(m.bending, "bending") == m.bending.slope
    assert torque_exponent(m.contact, "contact") == pytest.approx(m.contact.slope / 2, rel=1e-15)
    assert round(torque_exponent(m.contact, "contact"), 2) == 6.61


def test_iso_defaults_reproduce_the_checked_life_factor_line() -> None:
    m = iso_case_carburized()
    # Z_NT = 1.6 at 1e5 and 1.0 at 5e7 (gfsReboucas/Drivetrain ISO_6336.m, docs/durability.md §5)
    assert float(m.contact.cycles_to_failure(1.6 * m.contact.knee_stress)) == pytest.approx(
        1e5, rel=1e-12
    )
    assert m.contact.knee_cycles == 5e7 and round(m.contact.slope, 2) == 13.22
    assert m.contact.slope_low == pytest.approx(2 * m.contact.slope - 1, rel=1e-15)


# --------------------------------------------------------------------------------------------
# Wear: T13 and kinematics
# --------------------------------------------------------------------------------------------


def test_t13_archard_wear_per_pass() -> None:
    h = archard_wear_per_pass(1e-17, 1e6, 10.0 - 8.0, 10.0)
    assert h == pytest.approx(2.0e-12, rel=1e-14)
    assert h * 1e6 == pytest.approx(2.0e-6, rel=1e-14)  # 2.0 µm per 1e6 passes
    hz = hertz_line_contact(1e6, 0.015, effective_modulus(206e9, 0.3, 206e9, 0.3))
    assert round(hz.mean_pressure / 1e6) == 1217
    assert round(2 * hz.half_width * 2.0 / 10.0, 7) == 1.643e-4  # sliding distance s, m
    h_hertz = archard_wear_depth(1e-17, hz.mean_pressure, hz.half_width, 2.0, 10.0)
    assert h_hertz == pytest.approx(h, rel=1e-12)


def test_mesh_kinematics_are_conjugate_and_scale_with_speed(design: Design) -> None:
    slow = mesh_kinematics(design, 1000.0)
    fast = mesh_kinematics(design, 3000.0)
    rel = slow.pinion_velocity - slow.gear_velocity
    assert abs(float(slow.normal @ rel)) < 1e-12 * np.linalg.norm(rel)
    assert fast.sliding_speed == pytest.approx(3 * slow.sliding_speed, rel=1e-12)
    # profile sliding = difference of the rolling speeds across the contact line
    along = float(slow.sliding_velocity @ slow.across_line)
    assert abs(along) == pytest.approx(
        abs(slow.rolling_speed_pinion - slow.rolling_speed_gear), rel=1e-12
    )
    assert slow.sliding_speed > abs(along)  # hypoid: lengthwise sliding too


def test_tooth_wear_is_linear_in_the_coefficient_and_the_duty_time(design: Design) -> None:
    duty = duty_from_time_shares([300.0], [2000.0], [1.0], [_pulse(9000.0)], HOUR)
    w1 = tooth_wear(duty, design, "pinion", "drive", 1e-17)
    w2 = tooth_wear(duty, design, "pinion", "drive", 2e-17)
    w3 = tooth_wear(duty.scaled_time(2.0), design, "pinion", "drive", 1e-17)
    np.testing.assert_allclose(w2.depth, 2 * w1.depth, rtol=1e-14)
    np.testing.assert_allclose(w3.depth, 2 * w1.depth, rtol=1e-14)
    kin = mesh_kinematics(design, 2000.0)
    per_pass = 1e-17 * 9000.0 / w1.line_length * kin.sliding_speed / kin.rolling_speed_pinion
    np.testing.assert_allclose(w1.depth, per_pass * 2000.0 * 60.0, rtol=1e-12)


# --------------------------------------------------------------------------------------------
# Spectra: passes, flanks, pair classes
# --------------------------------------------------------------------------------------------


def test_ring_gear_teeth_see_one_over_u_as_many_passes() -> None:
    duty = duty_from_time_shares([200.0], [3000.0], [1.0], [_pulse(5000.0)], 10.0)
    p = tooth_spectra(duty, "pinion", "drive", 11, 41)
    g = tooth_spectra(duty, "gear", "drive", 11, 41)
    np.testing.assert_allclose(p.passes, 500.0, rtol=1e-15)
    np.testing.assert_allclose(g.passes, 500.0 * 11 / 41, rtol=1e-15)
    assert p.cycles[0].total_count == pytest.approx(500.0, rel=1e-15)
    assert g.n_teeth == 41


def test_pair_classes_of_a_period_two_response_map_onto_teeth() -> None:
    a, b = _pulse(1000.0), _pulse(2000.0)
    duty = DutyCycle((DutyPoint(100.0, 600.0, 60.0, (a, b)),))  # 600 pinion revolutions
    even = tooth_spectra(duty, "pinion", "drive", 12, 41)  # gcd(12, 2) = 2: one class each
    assert even.cycles[0].range_counts() == [(1000.0, 600.0)]
    assert even.cycles[1].range_counts() == [(2000.0, 600.0)]
    odd = tooth_spectra(duty, "pinion", "drive", 11, 41)  # gcd(11, 2) = 1: both, half each
    assert odd.cycles[3].range_counts() == [(1000.0, 300.0), (2000.0, 300.0)]


def test_flanks_split_the_signed_force_and_coast_torque_swaps_them() -> None:
    f = np.array([0.0, 500.0, 0.0, -300.0, 0.0])
    np.testing.assert_array_equal(flank_force(f, "drive"), [0, 500, 0, 0, 0])
    np.testing.assert_array_equal(flank_force(f, "coast"), [0, 0, 0, 300, 0])
    np.testing.assert_array_equal(flank_force(f, "coast", -1.0), [0, 500, 0, 0, 0])
    duty = DutyCycle((DutyPoint(-150.0, 600.0, 60.0, (f,)),))
    coast = tooth_spectra(duty, "pinion", "coast", 11, 41)
    assert coast.cycles[0].range_counts() == [(500.0, 600.0)]


# --------------------------------------------------------------------------------------------
# K_v map
# --------------------------------------------------------------------------------------------


def test_dynamic_factor_map_grid_mask_and_duplicates() -> None:
    pts = [
        KvPoint(1000.0, 100.0, 1.05),
        KvPoint(2000.0, 100.0, 1.30, contact_loss=True),
        KvPoint(1000.0, 300.0, 1.02),
        KvPoint(2000.0, 100.0, 1.40),  # the down sweep of the same cell
    ]
    m = dynamic_factor_map(pts)
    np.testing.assert_array_equal(m.pinion_speed_rpm, [1000.0, 2000.0])
    np.testing.assert_array_equal(m.pinion_torque, [100.0, 300.0])
    assert m.dynamic_factor[0, 1] == 1.40 and m.contact_loss[0, 1]
    assert np.isnan(m.dynamic_factor[1, 1]) and not m.simulated[1, 1]
    assert m.is_map
    with pytest.raises(ValueError):
        m.dynamic_factor[0, 0] = 2.0


def test_dynamic_factor_and_tooth_contact_loss() -> None:
    qs = np.array([0.0, 500.0, 1000.0, 1000.0, 500.0, 0.0])
    assert dynamic_factor([0.0, 0.0, 1200.0, 900.0, 400.0, 0.0], qs) == pytest.approx(1.2)
    assert not tooth_contact_loss([0.0, 0.0, 1200.0, 900.0, 400.0, 0.0], qs)  # late entry
    assert tooth_contact_loss([0.0, 600.0, 0.0, 900.0, 400.0, 0.0], qs)  # separates inside


# --------------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------------


def test_negative_time_share_names_the_field() -> None:
    with pytest.raises(SolverInputError, match=r"time_share\[1\]"):
        duty_from_time_shares(
            [1.0, 2.0], [1000.0, 1000.0], [0.5, -0.1], [_pulse(1.0), _pulse(1.0)], 10.0
        )
    with pytest.raises(SolverInputError, match="duration"):
        DutyPoint(1.0, 1000.0, -1.0, (_pulse(1.0),))


def test_unknown_material_field_names_the_field() -> None:
    with pytest.raises(SolverInputError, match=r"material\.bending\.knee_stres"):
        material_from_mapping({"bending": {"knee_stres": 1e9}})
    with pytest.raises(SolverInputError, match=r"material\.yield"):
        material_from_mapping({"yield": 1})
    with pytest.raises(SolverInputError, match=r"material\.contact\.slope"):
        material_from_mapping({"contact": {"slope": -1.0}})
    m = material_from_mapping({"contact": {"slope_below_knee": "inf"}, "critical_damage": 0.5})
    assert math.isinf(m.contact.slope_low) and m.critical_damage == 0.5


def test_empty_history_names_the_field() -> None:
    with pytest.raises(SolverInputError, match="history"):
        count_cycles([])
    with pytest.raises(SolverInputError, match=r"pass_forces\[0\]"):
        DutyPoint(1.0, 1000.0, 1.0, (np.zeros(0),))
    with pytest.raises(SolverInputError, match=r"passes\[1\]"):
        count_pass_train([_pulse(1.0), []])


def test_bad_stress_factor_and_duty_fields_are_named(design: Design) -> None:
    with pytest.raises(SolverInputError, match=r"stress_factors\.pinion\.drive\.bendng"):
        stress_factors_from_mapping({"pinion": {"drive": {"bendng": 1.0}}}, design)
    point = SimulatedPoint("p#0", 1000.0, 300.0, (_pulse(9e3),), (_pulse(9e3),))
    with pytest.raises(SolverInputError, match=r"duty\.points\[0\]\.speed"):
        duty_from_mapping(
            {"points": [{"point": 0, "time_share": 1, "speed": 1}]}, [point], block_duration=1.0
        )
    with pytest.raises(SolverInputError, match=r"duty\.points\[1\]\.time_share"):
        duty_from_mapping(
            {"points": [{"point": 0, "time_share": 1}, {"point": 0, "time_share": -2}]},
            [point],
            block_duration=1.0,
        )


def test_contact_stress_rejects_negative_force() -> None:
    with pytest.raises(SolverInputError, match="force"):
        contact_stress([-1.0], 8e6)


# --------------------------------------------------------------------------------------------
# End-to-end chains on a real NLTV result (reference design, built-in LTCA at 300 N·m)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def histories(design: Design) -> list[tuple[float, ToothForceHistory]]:
    from solver.ltca.builtin import generate_ltca
    from solver.nltv.history import tooth_force_history
    from solver.nltv.steady import solve_point
    from solver.nltv.system import NltvOptions, build_nltv_system
    from solver.synthesis import synthesize

    table = synthesize(generate_ltca(design, [300.0]), design, model="multi")
    system = build_nltv_system(design, table)
    options = NltvOptions(record_cycles=8, min_steps_per_cycle=64)
    out = []
    for f in CHAIN_FREQUENCIES:
        steady = solve_point(system, f, options)
        assert steady.status == "periodic" and steady.period == 1
        out.append((60.0 * f / design.teeth.pinion, tooth_force_history(system, steady)))
    return out


def _duty(histories: list[tuple[float, ToothForceHistory]], scale: float = 1.0) -> DutyCycle:
    return duty_from_time_shares(
        [300.0 * scale] * len(histories),
        [n for n, _ in histories],
        [1.0] * len(histories),
        [h.force * scale for _, h in histories],
        HOUR,
    )


def test_chain_a_tooth_loaded_once_per_revolution_gives_one_cycle_per_pass(
    histories: list[tuple[float, ToothForceHistory]],
) -> None:
    for _, h in histories:
        assert h.force[0] == 0.0 and h.force[-1] == 0.0
        one = count_cycles(h.force)
        train = count_pass_train([h.force] * 7)  # 7 pinion revolutions of one tooth
        main = train.valley == 0.0
        assert float(np.sum(train.count[main])) == 7.0
        np.testing.assert_array_equal(train.range[main], h.peak_force)
        assert train.total_count == pytest.approx(7 * one.total_count, rel=1e-15)
        _assert_same_counts(count_cycles(h.force, residue="periodic"), one)


def test_chain_doubling_the_duty_time_doubles_the_damage(
    design: Design, histories: list[tuple[float, ToothForceHistory]]
) -> None:
    material = iso_case_carburized()
    duty = _duty(histories)
    for member in ("pinion", "gear"):
        factors = reference_stress_factors(design, member)
        single = tooth_spectra(duty, member, "drive", 11, 41)
        double = tooth_spectra(duty.scaled_time(2.0), member, "drive", 11, 41)
        for mode in ("bending", "contact"):
            d1 = tooth_damage(single, factors, mode, material, required_life=3000 * HOUR)
            d2 = tooth_damage(double, factors, mode, material, required_life=3000 * HOUR)
            np.testing.assert_allclose(d2.damage, 2 * d1.damage, rtol=1e-12)
            np.testing.assert_allclose(d2.life, d1.life, rtol=1e-12)  # life in seconds
            assert np.all(d1.damage > 0.0) and np.all(np.isfinite(d1.damage))


@pytest.mark.parametrize("miner", ["elementary", "haibach"])
def test_chain_damage_rises_with_torque_at_the_curve_exponent(
    design: Design, histories: list[tuple[float, ToothForceHistory]], miner: str
) -> None:
    material = iso_case_carburized(miner=miner)  # type: ignore[arg-type]
    r = 2.0
    factors = reference_stress_factors(design, "pinion")
    base = tooth_spectra(_duty(histories), "pinion", "drive", 11, 41)
    high = tooth_spectra(_duty(histories, r), "pinion", "drive", 11, 41)
    for mode, stress_power in (("bending", 1.0), ("contact", 0.5)):
        d1 = tooth_damage(base, factors, mode, material, required_life=HOUR)
        d2 = tooth_damage(high, factors, mode, material, required_life=HOUR)
        curve = material.curve(mode)
        # at 300 N·m and 600 N·m all stresses are below the knee (σ_F ≈ 250/500 MPa vs
        # 1000 MPa, σ_H ≈ 830/1170 MPa vs 1500 MPa): one slope, k2 (= k1 for elementary)
        assert float(np.max(d2.max_stress)) < curve.knee_stress
        k = curve.slope_low * stress_power
        np.testing.assert_allclose(d2.damage / d1.damage, r**k, rtol=1e-12)
        # the safety factor S on stress: stresses × S reach D_crit at the required life
        c = factors.factor(mode) * d1.safety_factor[0]
        at_s = StressFactors(c, c)
        d_s = tooth_damage(base, at_s, mode, material, required_life=HOUR)
        np.testing.assert_allclose(d_s.damage, material.critical_damage, rtol=1e-10)
    # above the knee (every cycle, ripple included, above a 1 kPa knee) the exponent is k1
    low_knee = replace(
        material,
        bending=replace(material.bending, knee_stress=1e3),
        contact=replace(material.contact, knee_stress=1e3),
    )
    for mode, stress_power in (("bending", 1.0), ("contact", 0.5)):
        d1 = tooth_damage(base, factors, mode, low_knee, required_life=HOUR)
        d2 = tooth_damage(high, factors, mode, low_knee, required_life=HOUR)
        k = low_knee.curve(mode).slope * stress_power
        np.testing.assert_allclose(d2.damage / d1.damage, r**k, rtol=1e-12)


def test_chain_study_products(
    design: Design, histories: list[tuple[float, ToothForceHistory]]
) -> None:
    points = [
        SimulatedPoint(f"p#{i}", n, 300.0, (h.force,), (h.quasi_static_force,), "no_impact", 0.0)
        for i, (n, h) in enumerate(histories)
    ]
    duty = default_duty(points, HOUR)
    study = durability_study(
        design, points, duty, required_life=3000 * HOUR, wear_coefficient=1e-17
    )
    assert len(study.damage) == 8 and len(study.wear) == 4
    bend = study.result("pinion", "drive", "bending")
    np.testing.assert_allclose(bend.life, bend.life_blocks * HOUR, rtol=1e-15)
    np.testing.assert_allclose(bend.passes, sum(n for n, _ in histories) * 0.5 * 60, rtol=1e-12)
    coast = study.result("gear", "coast", "contact")
    assert np.all(coast.damage == 0.0) and np.all(np.isinf(coast.safety_factor))
    for mode, (p, t_eq) in study.equivalent_torque.items():
        assert t_eq == pytest.approx(300.0, rel=1e-12)
        assert p == torque_exponent(study.material.curve(mode), mode)
    kv = study.dynamic_factor
    assert kv.dynamic_factor.shape == (1, len(histories)) and not kv.is_map
    np.testing.assert_allclose(
        kv.dynamic_factor[0],
        [dynamic_factor(h.force, h.quasi_static_force) for _, h in histories],
        rtol=1e-15,
    )
    assert not kv.contact_loss.any()
    # a duty point at twice the torque scales the history linearly
    scaled = duty_from_mapping(
        {"points": [{"point": 0, "duration_s": 10.0, "pinion_torque": 600.0}]},
        points,
        block_duration=HOUR,
    )
    np.testing.assert_allclose(scaled.points[0].pass_forces[0], 2 * histories[0][1].force)
    assert equivalent_torque(scaled, 8.7) == pytest.approx(600.0, rel=1e-12)


def test_user_stress_factors_replace_the_derived_ones(design: Design) -> None:
    table = stress_factors_from_mapping({"gear": {"coast": {"bending": 3e4}}}, design)
    assert table[("gear", "coast")].bending == 3e4
    derived = reference_stress_factors(design, "gear", "coast")
    assert table[("gear", "coast")].contact == derived.contact
    assert table[("pinion", "drive")] == reference_stress_factors(design, "pinion", "drive")
    with pytest.raises(SolverInputError, match=r"stress_factors\.bending"):
        StressFactors(-1.0, 1.0)
