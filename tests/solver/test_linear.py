"""LTI analyses: modes, Campbell diagram, frequency response, contact-loss band and the single-
vs multi-point comparison (docs/formulation.md §4, §5, §7.7, §7.9, §7.15–7.17)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.linalg

from solver.design import Design
from solver.errors import SolverInputError
from solver.linear import (
    campbell,
    compare_models,
    contact_loss_band,
    frequency_response,
    modes,
)
from solver.mesh_params import constant_mesh
from solver.model import (
    N_DOF,
    TH_E,
    TH_GX,
    TH_GY,
    TH_GZ,
    TH_L,
    TH_PX,
    TH_PY,
    TH_PZ,
    build_model,
    static_equilibrium,
)
from tests.solver.test_model import (
    R_BG,
    R_BP,
    conjugate_direction,
    design_with,
    mean_mesh,
    ref_model,
    split_mesh,
    spur_design,
)

pytestmark = pytest.mark.physics

NO_DAMPING = {"support_ratio": 0.0, "shaft_ratio": 0.0, "mesh_ratio": 0.0}
BAND = np.linspace(20.0, 5000.0, 997)


def _peaks(f: np.ndarray, a: np.ndarray) -> np.ndarray:
    i = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] > a[2:])) + 1
    return np.asarray(f[i])


# ----------------------------------------------------------------------------------------------
# Modes
# ----------------------------------------------------------------------------------------------


def test_rigid_body_mode(design: Design) -> None:
    """§7.9: exactly one zero eigenvalue; θ_e = θ_pz, θ_pz/θ_gz = λ_gz/λ_pz = N_g/N_p,
    θ_gz = θ_L and no translation or tilt."""
    m = ref_model(design)
    r = modes(m)
    f = r.natural_frequencies_hz
    assert f[0] == 0.0 and f[1] > 1.0
    lam = scipy.linalg.eigh(m.K, m.M, eigvals_only=True)
    assert abs(lam[0]) < 1e-12 * lam[-1]
    phi = r.shapes[:, 0]
    assert phi[TH_E] / phi[TH_PZ] == pytest.approx(1.0, rel=1e-9)
    assert phi[TH_GZ] / phi[TH_L] == pytest.approx(1.0, rel=1e-9)
    ratio = phi[TH_PZ] / phi[TH_GZ]
    assert ratio == pytest.approx(m.lambda_gz_mean / m.lambda_pz_mean, rel=1e-9)
    assert abs(ratio - 41 / 11) < 1e-4
    translations, tilts = phi[[0, 1, 2, 6, 7, 8]], phi[[TH_PX, TH_PY, TH_GX, TH_GY]]
    assert np.max(np.abs(translations)) < 1e-9 * m.lambda_pz_mean * abs(phi[TH_PZ])
    assert np.max(np.abs(tilts)) < 1e-9 * abs(phi[TH_PZ])
    assert r.mesh_energy_fraction[0] == 0.0
    assert r.dominant_dof[0] == "theta_L"


def test_modes_are_mass_normalised(design: Design) -> None:
    m = ref_model(design)
    r = modes(m)
    phi = r.shapes
    np.testing.assert_allclose(phi.T @ m.M @ phi, np.eye(N_DOF), atol=1e-10)
    np.testing.assert_allclose(phi.T @ m.K @ phi, np.diag(r.angular_frequencies**2),
                               atol=1e-8 * r.angular_frequencies[-1] ** 2)
    np.testing.assert_allclose(r.kinetic_energy_fraction.sum(axis=0), 1.0, rtol=1e-12)
    assert np.all(np.diff(r.natural_frequencies_hz) >= 0)
    with pytest.raises(SolverInputError, match="campbell"):
        modes(m, pinion_speed=100.0)


def test_mesh_energy_fractions_of_a_single_point_sum_to_one(design: Design) -> None:
    """§4: with one interface, Σ_r η_r = k h̃ᵀK⁺h̃ = 1 (the supports carry no torsion)."""
    r = modes(ref_model(design))
    assert np.all((r.mesh_energy_fraction >= 0) & (r.mesh_energy_fraction <= 1))
    assert r.mesh_energy_fraction.sum() == pytest.approx(1.0, rel=1e-9)


def test_spur_limit_rigid_supports_mesh_mode() -> None:
    """§7.7: with rigid supports and weak shafts one mode has ω² = k(r_bp²/I_p + r_bg²/I_g)."""
    d = spur_design(pinion_support=[1e14] * 5, gear_support=[1e14] * 5, shafts=(1e-3, 1e-3))
    r = modes(build_model(d, constant_mesh(d)))
    expected = np.sqrt(3e8 * (R_BP**2 / 1.5e-3 + R_BG**2 / 0.06)) / (2 * np.pi)
    i = int(np.argmin(np.abs(r.natural_frequencies_hz - expected)))
    assert r.natural_frequencies_hz[i] == pytest.approx(expected, rel=1e-4)
    assert r.mesh_energy_fraction[i] == pytest.approx(1.0, rel=1e-4)


def _classical_spur_eigenvalues(d: Design) -> np.ndarray:
    """An independent translational–torsional spur model, written in the ROSS form of the DTE
    with both rotations positive in the same (+z) sense and ψ the angle of the LOA:
    δ = (x₁ − x₂) sin ψ + (y₁ − y₂) cos ψ + r_b1 t₁ + r_b2 t₂. DOFs (x₁, y₁, t₁, x₂, y₂, t₂,
    t_e, t_L) in the global frame, plus the six support-only modes (z, θx, θy of each body)
    that the mesh does not touch in this limit. Returns the 14 ω², ascending."""
    psi = -np.deg2rad(20.0)  # LOA (sin ψ, cos ψ) = (−sin α, cos α)
    g = np.array([np.sin(psi), np.cos(psi), R_BP, -np.sin(psi), -np.cos(psi), R_BG, 0, 0])
    kp, kg = d.supports.pinion.stiffness, d.supports.gear.stiffness
    k_e = d.shafts.engine_to_pinion.torsional_stiffness
    k_l = d.shafts.gear_to_load.torsional_stiffness
    k = 3e8 * np.outer(g, g) + np.diag([kp[0], kp[1], 0, kg[0], kg[1], 0, 0, 0])
    for a, b, ks in ((2, 6, k_e), (5, 7, k_l)):
        k[[a, b], [a, b]] += ks
        k[[a, b], [b, a]] -= ks
    b = d.bodies
    mass = np.diag([3.0, 3.0, 1.5e-3, 10.0, 10.0, 0.06, b.engine.inertia, b.load.inertia])
    planar = scipy.linalg.eigh(k, mass, eigvals_only=True)
    out_of_plane = [kp[2] / 3.0, kp[3] / 8e-3, kp[4] / 8e-3,
                    kg[2] / 10.0, kg[3] / 0.035, kg[4] / 0.035]
    return np.sort(np.concatenate([planar, out_of_plane]))


def test_spur_limit_flexible_supports_match_the_classical_model() -> None:
    """§7.7: the 14-DOF eigenvalues equal the classical spur model's (rtol 1e-8)."""
    d = spur_design()
    r = modes(build_model(d, constant_mesh(d)))
    expected = _classical_spur_eigenvalues(d)
    omega2 = r.angular_frequencies**2
    np.testing.assert_allclose(omega2[1:], expected[1:], rtol=1e-8)
    assert abs(expected[0]) < 1e-9 * expected[-1]


# ----------------------------------------------------------------------------------------------
# Campbell: §7.16 gyroscopic, §7.17 damping
# ----------------------------------------------------------------------------------------------


def test_campbell_at_rest_without_damping_equals_the_undamped_modes() -> None:
    """§7.16: Ω = 0 and C = 0 give the undamped natural frequencies and zero damping."""
    d = design_with(damping=NO_DAMPING)
    m = build_model(d, constant_mesh(d))
    c = campbell(m, [0.0])
    f = modes(m).natural_frequencies_hz
    np.testing.assert_allclose(c.natural_frequencies_hz[0, 1:], f[1:], rtol=1e-8)
    np.testing.assert_allclose(c.damped_frequencies_hz[0, 1:], f[1:], rtol=1e-8)
    assert c.natural_frequencies_hz[0, 0] == 0.0
    np.testing.assert_allclose(c.damping_ratios, 0.0, atol=1e-8)


def test_campbell_is_speed_independent_without_gyroscopic_terms(design: Design) -> None:
    """§7.16: G = 0 leaves the eigenvalues independent of speed."""
    c = campbell(ref_model(design), [0.0, 800.0, 2500.0], gyroscopic=False)
    np.testing.assert_allclose(c.natural_frequencies_hz, c.natural_frequencies_hz[[0, 0, 0]],
                               rtol=1e-10)
    np.testing.assert_allclose(c.damping_ratios[:, 1:], c.damping_ratios[[0, 0, 0], 1:],
                               rtol=1e-8)
    np.testing.assert_array_equal(c.whirl, 0)


@pytest.mark.parametrize(("body", "tilt", "i_x", "i_z", "speed_ratio"), [
    ("pinion", (TH_PX, TH_PY), 8e-3, 1.5e-3, 1.0),
    ("gear", (TH_GX, TH_GY), 0.035, 0.06, 11 / 41),
])
def test_gyroscopic_splitting_of_a_decoupled_tilting_rotor(
    body: str, tilt: tuple[int, int], i_x: float, i_z: float, speed_ratio: float
) -> None:
    """§7.16 simple tilting case: in the spur limit the tilts do not touch the mesh, so each
    body is a rigid rotor on an isotropic tilt spring k_t:
    ω_f,b = ±a + √(a² + k_t/I_x), a = I_z Ω/(2 I_x), split ω_f − ω_b = I_z Ω/I_x exactly;
    the upper branch whirls forward, the lower backward."""
    k_t = 2e6 if body == "pinion" else 5e6
    d = spur_design(pinion_support=(4e8, 3e8, 2e8, 2e6, 2e6),
                    gear_support=(6e8, 5e8, 4e8, 5e6, 5e6), damping=NO_DAMPING)
    m = build_model(d, constant_mesh(d))
    omega_p = 1500.0
    c = campbell(m, [omega_p])
    a = i_z * omega_p * speed_ratio / (2 * i_x)
    w0 = np.sqrt(k_t / i_x)
    wn = 2 * np.pi * c.natural_frequencies_hz[0]
    for sign, whirl in ((1.0, 1), (-1.0, -1)):
        expected = sign * a + np.sqrt(a**2 + w0**2)
        j = int(np.argmin(np.abs(wn - expected)))
        assert wn[j] == pytest.approx(expected, rel=1e-8)
        assert c.whirl[0, j] == whirl
        shape = c.shapes[0, :, j]
        assert np.linalg.norm(np.delete(shape, tilt)) < 1e-8 * np.linalg.norm(shape[list(tilt)])


def test_gyroscopic_splitting_of_the_reference_gear_tilt_pair(design: Design) -> None:
    """§7.16 on the coupled reference design: the gear-tilt pair near 1.9 kHz splits into
    forward/backward whirl, the split grows ∝ Ω and is close to I_gz Ω_g / I_gx."""
    speeds = np.array([0.0, 500.0, 1000.0, 2000.0])
    c = campbell(ref_model(design), speeds)
    f0 = c.natural_frequencies_hz[0]
    pair = np.flatnonzero(np.abs(f0 - np.sqrt(5e6 / 0.035) / (2 * np.pi)) < 10.0)
    assert pair.size == 2
    f = c.natural_frequencies_hz[1:, pair]
    upper = np.argmax(f, axis=1)
    assert np.all(c.whirl[1:, pair][np.arange(3), upper] == 1)
    assert np.all(c.whirl[1:, pair][np.arange(3), 1 - upper] == -1)
    split = 2 * np.pi * (f.max(axis=1) - f.min(axis=1))
    np.testing.assert_allclose(split / speeds[1:], split[0] / speeds[1], rtol=0.03)
    expected = 0.06 * speeds[1:] * 11 / 41 / 0.035
    np.testing.assert_allclose(split, expected, rtol=0.05)


def test_modal_damping_reproduces_the_modal_ratios(design: Design) -> None:
    """§7.17: state-space eigenvalues give ζ_r = 0.05 for every elastic mode and 0 for the rigid
    mode; |s_r| = ω_r."""
    m = ref_model(design, model="modal", modal_ratio=0.05)
    c = campbell(m, [0.0])
    np.testing.assert_allclose(c.damping_ratios[0, 1:], 0.05, rtol=1e-6)
    assert c.damping_ratios[0, 0] == 0.0
    f = modes(m).natural_frequencies_hz
    np.testing.assert_allclose(c.natural_frequencies_hz[0, 1:], f[1:], rtol=1e-8)
    np.testing.assert_allclose(c.damped_frequencies_hz[0, 1:], f[1:] * np.sqrt(1 - 0.05**2),
                               rtol=1e-8)


def test_campbell_rejects_bad_speeds(design: Design) -> None:
    with pytest.raises(SolverInputError, match="pinion_speeds"):
        campbell(ref_model(design), [[1.0, 2.0]])


# ----------------------------------------------------------------------------------------------
# Frequency response
# ----------------------------------------------------------------------------------------------


def _torsional_sdof() -> tuple[Any, float, float, float]:
    """Spur limit with rigid supports, free shafts, mesh damping only: model, k, c, m_e."""
    d = spur_design(pinion_support=[1e16] * 5, gear_support=[1e16] * 5, shafts=(1e-6, 1e-6),
                    damping={"support_ratio": 0.0, "shaft_ratio": 0.0, "mesh_ratio": 0.05})
    m = build_model(d, constant_mesh(d))
    m_e = 1 / (R_BP**2 / 1.5e-3 + R_BG**2 / 0.06)
    return m, 3e8, float(m.mesh_damping[0]), m_e


def test_frequency_response_torsional_sdof_limit() -> None:
    """With rigid supports the mesh coordinate δ obeys m_e δ̈ + c δ̇ + k δ = k e + c ė, so
    DTE/Ê = (k + iωc)/(k + iωc − ω² m_e) and F̂ = m_e ω² DTE (rtol 1e-6)."""
    m, k, c, m_e = _torsional_sdof()
    assert c == pytest.approx(2 * 0.05 * np.sqrt(k * m_e), rel=1e-12)
    a = 2e-6
    r = frequency_response(m, BAND, te_amplitude=a)
    w = 2 * np.pi * BAND
    kc = k + 1j * w * c
    dte = a * kc / (kc - w**2 * m_e)
    np.testing.assert_allclose(r.dte[:, 0], dte, rtol=1e-6)
    np.testing.assert_allclose(r.mesh_force[:, 0], m_e * w**2 * dte, rtol=1e-6)
    np.testing.assert_allclose(r.net_force_loa, r.mesh_force[:, 0], rtol=1e-12)
    np.testing.assert_allclose(r.angular_dte, dte / R_BG, rtol=1e-6)
    np.testing.assert_allclose(r.te, [a])


def test_contact_loss_band_on_the_sdof_limit() -> None:
    """§5 predictor: the band {f : |F̂| ≥ F̄} equals the closed-form band around resonance."""
    m, k, c, m_e = _torsional_sdof()
    r = frequency_response(m, BAND)
    w = 2 * np.pi * BAND
    kc = k + 1j * w * c
    force = np.abs(1e-6 * kc * m_e * w**2 / (kc - w**2 * m_e))
    mean = 0.5 * force.max()
    band = contact_loss_band(r, mean)
    np.testing.assert_array_equal(band.mask, force >= mean)
    f_res = np.sqrt(k / m_e) / (2 * np.pi)
    assert len(band.intervals) == 1
    lo, hi = band.intervals[0]
    assert lo < f_res < hi
    assert band.mask[(BAND >= lo) & (BAND <= hi)].all()
    assert not contact_loss_band(r, 2 * force.max()).mask.any()
    with pytest.raises(SolverInputError, match="mean_force"):
        contact_loss_band(r, 0.0)


def test_reference_frequency_response_has_a_mesh_band_resonance(design: Design) -> None:
    m = ref_model(design)
    r = frequency_response(m, BAND)
    peaks = _peaks(BAND, np.abs(r.dte[:, 0]))
    in_band = peaks[(peaks >= 1000) & (peaks <= 3000)]
    assert in_band.size > 0
    f_n = modes(m).natural_frequencies_hz
    nearest = np.min(np.abs(f_n[:, None] - in_band[None, :]) / in_band, axis=0)
    assert np.all(nearest < 0.05)
    # at low frequency the DTE follows the TE (the drivetrain rotates freely)
    assert abs(r.dte[0, 0]) == pytest.approx(1e-6, rel=0.02)
    # the rigid mode does not load the mesh: the static mesh force is not excited
    s = static_equilibrium(m)
    assert np.max(np.abs(r.net_force_loa)) < s.total_mesh_force


def test_loaded_te_excitation_is_the_angular_te_projected_on_each_interface(design: Design) -> None:
    mesh = mean_mesh(design, np.array([0.091105, 0.012804, 0.020]),
                     np.array([0.433904, 0.882777, 0.180090]), [3e8],
                     te_harmonics=[0.0, 2e-5, 1e-5 - 5e-6j])
    m = build_model(design, mesh)
    f = np.array([300.0, 800.0, 1200.0])
    loaded = frequency_response(m, f, excitation="loaded_te", harmonic=2, gyroscopic=False)
    lam_g = mesh.h_gear[0, 5]
    unit = frequency_response(m, 2 * f, te_amplitude=lam_g * 1.0, gyroscopic=False)
    theta = 1e-5 - 5e-6j
    np.testing.assert_allclose(loaded.te, [lam_g * theta])
    np.testing.assert_allclose(loaded.displacement, unit.displacement * theta, rtol=1e-12)
    np.testing.assert_allclose(loaded.excitation_frequencies_hz, 2 * f)
    with pytest.raises(SolverInputError, match="te_harmonics"):
        frequency_response(ref_model(design), f, excitation="loaded_te")
    with pytest.raises(SolverInputError, match="harmonic"):
        frequency_response(m, f, harmonic=0)
    with pytest.raises(SolverInputError, match="mesh_frequencies_hz"):
        frequency_response(m, [-1.0])


def test_gyroscopic_terms_change_the_frequency_response_only_slightly(design: Design) -> None:
    m = ref_model(design)
    on = frequency_response(m, BAND)
    off = frequency_response(m, BAND, gyroscopic=False)
    diff = np.max(np.abs(on.dte - off.dte)) / np.max(np.abs(off.dte))
    assert 1e-6 < diff < 0.2


# ----------------------------------------------------------------------------------------------
# §7.15 multi-point vs single point
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("damping_model", ["element", "modal"])
def test_identical_pairs_equal_the_single_point(damping_model: str) -> None:
    """§7.15: n pairs with the same h and e and k_j = k/n reproduce the single-point modes and
    frequency response (rtol 1e-10)."""
    d = design_with(damping={"model": damping_model})
    single, multi = build_model(d, constant_mesh(d)), build_model(d, split_mesh(d, 3))
    ms, mm = modes(single), modes(multi)
    np.testing.assert_allclose(mm.natural_frequencies_hz[1:], ms.natural_frequencies_hz[1:],
                               rtol=1e-10)
    np.testing.assert_allclose(mm.mesh_energy_fraction, ms.mesh_energy_fraction, rtol=1e-10,
                               atol=1e-12)
    rs, rm = frequency_response(single, BAND), frequency_response(multi, BAND)
    scale = np.max(np.abs(rs.dte))
    for j in range(3):
        np.testing.assert_allclose(rm.dte[:, j], rs.dte[:, 0], rtol=1e-10, atol=1e-10 * scale)
    np.testing.assert_allclose(rm.mesh_force.sum(axis=1), rs.mesh_force[:, 0], rtol=1e-10,
                               atol=1e-10 * np.max(np.abs(rs.mesh_force)))
    np.testing.assert_allclose(rm.net_force, rs.net_force, rtol=1e-10,
                               atol=1e-10 * np.max(np.abs(rs.net_force)))
    np.testing.assert_allclose(rm.angular_dte, rs.angular_dte, rtol=1e-10,
                               atol=1e-10 * np.max(np.abs(rs.angular_dte)))
    c = compare_models(d, constant_mesh(d), split_mesh(d, 3), BAND)
    assert c.stiffness_difference_norm < 1e-6
    assert c.max_angular_dte_difference < 1e-9 and c.max_net_force_difference < 1e-9


def test_distinct_pairs_differ_by_the_second_order_stiffness_term(design: Design) -> None:
    """§7.15: pairs at R ± s·t (t ⟂ L along a conjugate direction, k/2 each) have the mean h̃ of
    the single point, so Σ k_j h̃_j h̃_jᵀ − k h̃ h̃ᵀ = Σ k_j δ̃_j δ̃_jᵀ (δ̃_j = h̃_j − h̃: λ is linear
    in R); the rigid mode stays singular and the LTI responses differ by a small, nonzero
    amount."""
    spread = 0.008
    offsets = spread * np.outer([-1.0, 1.0], conjugate_direction(design))
    multi = split_mesh(design, 2, offsets)
    c = compare_models(design, constant_mesh(design), multi, BAND)
    single = build_model(design, constant_mesh(design))
    delta = build_model(design, multi).h_tilde - single.h_tilde  # (2, 14)
    expected = 1.5e8 * delta.T @ delta
    np.testing.assert_allclose(c.stiffness_difference, expected, rtol=1e-6,
                               atol=1e-9 * np.max(np.abs(expected)))
    assert c.stiffness_difference_relative > 1e-4
    assert modes(build_model(design, multi)).natural_frequencies_hz[0] == 0.0
    assert 1e-5 < c.max_angular_dte_difference < 0.5
    assert 1e-5 < c.max_net_force_difference < 0.5
    with pytest.raises(SolverInputError, match="single"):
        compare_models(design, multi, multi, BAND)
