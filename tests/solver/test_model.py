"""The 14-DOF model: matrix invariants, the spur/helical limits of the directional vectors, the
damping constructions and the static balance (docs/formulation.md §3, §7.7–7.10, §7.15).

The helpers at the top (design variants, hand-built mean meshes) are also used by
test_linear.py.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pytest
import scipy.linalg

from solver.design import Design, parse_design
from solver.errors import SolverInputError
from solver.geometry import directional_vector
from solver.mesh_params import MeanMesh, constant_mesh
from solver.model import (
    GEAR,
    N_DOF,
    PINION,
    TH_E,
    TH_GX,
    TH_GY,
    TH_GZ,
    TH_L,
    TH_PX,
    TH_PY,
    TH_PZ,
    HypoidModel,
    build_model,
    static_equilibrium,
)
from solver.reference import reference_design_dict

pytestmark = pytest.mark.physics

# ----------------------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------------------

#: Spur-limit geometry: base radii (ratio N_p/N_g = 11/41) and pressure angle.
R_BP = 0.02
R_BG = R_BP * 41 / 11
ALPHA = np.deg2rad(20.0)
#: The reference design's single-point mesh point and line of action (gear = global frame).
REF_POINT = np.array([0.091105, 0.012804, 0.020])
REF_LOA = np.array([0.433904, 0.882777, 0.180090])


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def design_with(**over: Any) -> Design:
    """The reference design with nested fields replaced (dicts merge, other values replace)."""
    return parse_design(_merge(reference_design_dict(), over))


def spur_design(
    *,
    beta_b: float = 0.0,
    axial_offset: float = 0.0,
    pinion_support: Sequence[float] = (4e8, 3e8, 2e8, 2e6, 1.5e6),
    gear_support: Sequence[float] = (6e8, 5e8, 4e8, 5e6, 4e6),
    shafts: tuple[float, float] = (3e4, 2e5),
    damping: Mapping[str, Any] | None = None,
) -> Design:
    """Antiparallel axes (Z_g = −Z_p), the mesh point at the pitch point in the mid-plane
    (shifted by ``axial_offset`` along Z_p), the LOA tangent to both base circles and tilted by
    the base helix angle ``beta_b`` (rad) out of the transverse plane.

    Global frame = pinion frame; the gear centre is at (C, 0, 0) with X_g = x, Y_g = −y,
    Z_g = −z, so both λ_pz and λ_gz are positive.
    """
    r_p, r_g = R_BP / np.cos(ALPHA), R_BG / np.cos(ALPHA)
    transverse = np.array([-np.sin(ALPHA), np.cos(ALPHA), 0.0])
    loa = np.cos(beta_b) * transverse + np.sin(beta_b) * np.array([0.0, 0.0, 1.0])
    return design_with(
        frames={
            "pinion": {"origin": [0.0, 0.0, 0.0], "x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]},
            "gear": {"origin": [r_p + r_g, 0.0, 0.0], "x": [1, 0, 0], "y": [0, -1, 0],
                     "z": [0, 0, -1]},
        },
        supports={"pinion": {"stiffness": list(pinion_support)},
                  "gear": {"stiffness": list(gear_support)}},
        shafts={"engine_to_pinion": {"torsional_stiffness": shafts[0]},
                "gear_to_load": {"torsional_stiffness": shafts[1]}},
        damping=dict(damping or {}),
        mesh_constant={"point": [r_p, 0.0, axial_offset], "line_of_action": loa.tolist(),
                       "stiffness": 3e8},
    )


def mean_mesh(
    design: Design,
    points: np.ndarray,
    loas: np.ndarray,
    stiffness: Sequence[float],
    *,
    te_unloaded: Sequence[float] | None = None,
    te_harmonics: Sequence[complex] = (),
) -> MeanMesh:
    """A hand-built multi-point MeanMesh from mesh points and LOAs in the global frame."""
    points, loas = np.atleast_2d(points), np.atleast_2d(loas)
    n = points.shape[0]
    fp, fg = design.frames.pinion, design.frames.gear
    h_p = directional_vector(points, loas, fp.origin_array, fp.axes)
    h_g = directional_vector(points, loas, fg.origin_array, fg.axes)
    k = np.asarray(stiffness, dtype=float)
    e = np.zeros(n) if te_unloaded is None else np.asarray(te_unloaded, dtype=float)
    share = k / k.sum() if k.sum() > 0 else np.zeros(n)
    force = design.operating.pinion_torque / (share @ h_p[:, 5]) * share if share.any() else share
    return MeanMesh(
        kind="multi", pairs=np.arange(n), h_pinion=h_p, h_gear=h_g, stiffness=k, force=force,
        te_loaded=e, te_unloaded=e, line_of_action=loas, mesh_point=points,
        pinion_torque=design.operating.pinion_torque,
        te_harmonics=np.asarray(te_harmonics, dtype=complex),
    )


def split_mesh(design: Design, n: int, offsets: np.ndarray | None = None,
               te: float = 0.0) -> MeanMesh:
    """n pairs on the design's single-point LOA, k_j = k/n, mesh points R + offsets_j."""
    mc = design.mesh_constant
    assert mc is not None
    off = np.zeros((n, 3)) if offsets is None else offsets
    points = np.asarray(mc.point) + off
    loas = np.tile(constant_mesh(design).line_of_action[0], (n, 1))   # the unit-normalized LOA
    return mean_mesh(design, points, loas, [mc.stiffness / n] * n, te_unloaded=[te] * n)


def conjugate_direction(design: Design) -> np.ndarray:
    """Unit t ⟂ L along which a mesh point can slide keeping λ_gz/λ_pz (docs/formulation.md §7.4):
    δλ_lz = s t·(L × Z_l), so t ⟂ (L × Z_g − ρ L × Z_p) with ρ = λ_gz/λ_pz."""
    mc = design.mesh_constant
    assert mc is not None
    loa = np.asarray(mc.line_of_action)
    mesh = constant_mesh(design)
    rho = mesh.h_gear[0, 5] / mesh.h_pinion[0, 5]
    z_p, z_g = design.frames.pinion.axes[:, 2], design.frames.gear.axes[:, 2]
    t = np.cross(loa, np.cross(loa, z_g) - rho * np.cross(loa, z_p))
    return np.asarray(t / np.linalg.norm(t))


def ref_model(design: Design, **damping: Any) -> HypoidModel:
    d = design_with(damping=damping) if damping else design
    return build_model(d, constant_mesh(d))


# ----------------------------------------------------------------------------------------------
# Matrix invariants
# ----------------------------------------------------------------------------------------------


def _assert_psd(a: np.ndarray) -> None:
    np.testing.assert_allclose(a, a.T, rtol=0, atol=1e-12 * np.max(np.abs(a)))
    assert np.linalg.eigvalsh(a)[0] >= -1e-9 * np.max(np.abs(a))


@pytest.mark.parametrize("damping_model", ["element", "modal"])
def test_matrices_have_their_symmetries(design: Design, damping_model: str) -> None:
    d = design_with(damping={"model": damping_model})
    offsets = 0.004 * np.outer([-1, 0, 1], conjugate_direction(d))
    for mesh in (constant_mesh(d), split_mesh(d, 3, offsets)):
        m = build_model(d, mesh)
        np.testing.assert_array_equal(m.M, np.diag(np.diag(m.M)))
        assert np.all(np.diag(m.M) > 0)
        for a in (m.K, m.K_structure, m.K_mesh, m.C, m.C_structure, m.C_mesh):
            _assert_psd(a)
        g = m.gyroscopic(1234.0)
        np.testing.assert_array_equal(g, -g.T)
        assert not m.K.flags.writeable and not m.h_tilde.flags.writeable


def test_dof_layout_and_mesh_stiffness(design: Design) -> None:
    mesh = constant_mesh(design)
    m = build_model(design, mesh)
    np.testing.assert_array_equal(m.h_tilde[0, PINION], mesh.h_pinion[0])
    np.testing.assert_array_equal(m.h_tilde[0, GEAR], -mesh.h_gear[0])
    np.testing.assert_array_equal(m.h_tilde[0, 12:], 0.0)
    k = mesh.stiffness[0]
    np.testing.assert_allclose(m.K_mesh, k * np.outer(m.h_tilde[0], m.h_tilde[0]), rtol=1e-14)
    k_e = design.shafts.engine_to_pinion.torsional_stiffness
    k_l = design.shafts.gear_to_load.torsional_stiffness
    assert m.K_structure[TH_E, TH_E] == pytest.approx(k_e)
    assert m.K_structure[TH_E, TH_PZ] == pytest.approx(-k_e)
    assert m.K_structure[TH_PZ, TH_PZ] == pytest.approx(k_e)
    assert m.K_structure[TH_GZ, TH_L] == pytest.approx(-k_l)
    assert m.K_structure[TH_L, TH_L] == pytest.approx(k_l)
    np.testing.assert_array_equal(m.K_structure[:5, :5], design.supports.pinion.matrix()[:5, :5])
    b = design.bodies
    np.testing.assert_allclose(np.diag(m.M), [3, 3, 3, 8e-3, 8e-3, 1.5e-3, 10, 10, 10, 0.035,
                                              0.035, 0.06, b.engine.inertia, b.load.inertia])


def test_gyroscopic_blocks(design: Design) -> None:
    m = ref_model(design)
    omega_p = 1000.0
    g = m.gyroscopic(omega_p)
    assert g[TH_PX, TH_PY] == pytest.approx(1.5e-3 * omega_p)
    assert g[TH_PY, TH_PX] == pytest.approx(-1.5e-3 * omega_p)
    assert g[TH_GX, TH_GY] == pytest.approx(0.06 * omega_p * 11 / 41)
    assert np.count_nonzero(g) == 4
    assert m.mesh_frequency_to_pinion_speed(183.33) == pytest.approx(2 * np.pi * 183.33 / 11)


def test_rigid_drivetrain_motion_is_in_the_null_space(design: Design) -> None:
    """§7.9 at matrix level: θ_e = θ_pz = λ_gz/λ_pz · θ_gz, θ_gz = θ_L stores no energy."""
    m = ref_model(design)
    u = np.zeros(N_DOF)
    u[[TH_E, TH_PZ]] = m.lambda_gz_mean / m.lambda_pz_mean
    u[[TH_GZ, TH_L]] = 1.0
    assert np.linalg.norm(m.K @ u) < 1e-9 * np.linalg.norm(m.K) * np.linalg.norm(u)
    assert np.linalg.norm(m.C @ u) < 1e-9 * np.linalg.norm(m.C) * np.linalg.norm(u)


# ----------------------------------------------------------------------------------------------
# §7.7 / §7.8 directional vectors in the spur and helical limits
# ----------------------------------------------------------------------------------------------


def test_spur_limit_directional_vectors() -> None:
    """§7.7: λ_pz = r_bp, λ_gz = r_bg, λ_x = λ_y = 0, n_z = 0."""
    d = spur_design()
    m = build_model(d, constant_mesh(d))
    h_p, h_g = m.mesh.h_pinion[0], m.mesh.h_gear[0]
    np.testing.assert_allclose(h_p[[2, 3, 4]], 0.0, atol=1e-15)
    np.testing.assert_allclose(h_g[[2, 3, 4]], 0.0, atol=1e-15)
    assert h_p[5] == pytest.approx(R_BP, rel=1e-12)
    assert h_g[5] == pytest.approx(R_BG, rel=1e-12)


def test_helical_limit_directional_vectors() -> None:
    """§7.8: n_z = sin β_b gives axial components ±sin β_b; an axial offset b of the mesh point
    gives λ_x, λ_y equal to the hand-computed (R × L)·X, (R × L)·Y."""
    beta, b = np.deg2rad(25.0), 0.012
    d = spur_design(beta_b=beta, axial_offset=b)
    m = build_model(d, constant_mesh(d))
    h_p, h_g = m.mesh.h_pinion[0], m.mesh.h_gear[0]
    assert h_p[2] == pytest.approx(np.sin(beta), rel=1e-12)
    assert h_g[2] == pytest.approx(-np.sin(beta), rel=1e-12)
    assert m.h_tilde[0, 2] == pytest.approx(np.sin(beta))
    assert m.h_tilde[0, 8] == pytest.approx(np.sin(beta))  # −h_g,z
    r_p, r_g = R_BP / np.cos(ALPHA), R_BG / np.cos(ALPHA)
    nx, ny, nz = -np.sin(ALPHA) * np.cos(beta), np.cos(ALPHA) * np.cos(beta), np.sin(beta)
    # pinion frame = global: R_p = (r_p, 0, b)
    np.testing.assert_allclose(h_p[3:], [0 * nz - b * ny, b * nx - r_p * nz, r_p * ny - 0 * nx],
                               rtol=1e-12)
    # gear frame: X = x, Y = −y, Z = −z; R_g = (−r_g, 0, −b) and L_g = (nx, −ny, −nz)
    lx, ly, lz = nx, -ny, -nz
    rx, ry, rz = -r_g, 0.0, -b
    np.testing.assert_allclose(h_g[3:], [ry * lz - rz * ly, rz * lx - rx * lz, rx * ly - ry * lx],
                               rtol=1e-12)
    assert h_g[5] == pytest.approx(R_BG * np.cos(beta), rel=1e-12)
    assert m.K_mesh[2, 2] == pytest.approx(3e8 * np.sin(beta) ** 2)


# ----------------------------------------------------------------------------------------------
# Damping constructions
# ----------------------------------------------------------------------------------------------


def _bearing_matrix(a: Sequence[float], k_r: float, k_a: float, k_t: float) -> list[list[float]]:
    """Physics.md §3.1 assembly of a 6×6 support from bearings at axial positions a."""
    k = np.zeros((6, 6))
    for ak in a:
        k[0, 0] += k_r
        k[1, 1] += k_r
        k[2, 2] += k_a
        k[0, 4] += k_r * ak
        k[1, 3] -= k_r * ak
        k[3, 3] += k_r * ak**2 + k_t
        k[4, 4] += k_r * ak**2 + k_t
    k[4, 0], k[3, 1] = k[0, 4], k[1, 3]
    return k.tolist()


def test_element_support_damping_gives_every_body_mode_its_ratio() -> None:
    """Full 6×6 overhung support: Φ_bᵀ C_b Φ_b = diag(2ζ ω_b) for the body on its support."""
    zeta = 0.04
    d = design_with(supports={"pinion": {"stiffness": _bearing_matrix([-0.03, 0.07], 2e8, 3e8,
                                                                      1e5)}},
                    damping={"support_ratio": zeta})
    m = build_model(d, constant_mesh(d))
    mass = np.diag(m.M)[:5]
    lam, phi = scipy.linalg.eigh(d.supports.pinion.matrix()[:5, :5], np.diag(mass))
    modal = phi.T @ m.C_structure[:5, :5] @ phi
    np.testing.assert_allclose(modal, np.diag(2 * zeta * np.sqrt(lam)), rtol=1e-10,
                               atol=1e-10 * np.max(np.abs(modal)))
    np.testing.assert_array_equal(m.C_structure[PINION, PINION][5, :5], 0.0)


def test_element_damping_values(design: Design) -> None:
    m = ref_model(design)
    dm, b = design.damping, design.bodies
    k_x = design.supports.gear.matrix()[0, 0]
    assert m.C_structure[6, 6] == pytest.approx(2 * dm.support_ratio * np.sqrt(k_x * 10.0))
    i_eq = b.engine.inertia * 1.5e-3 / (b.engine.inertia + 1.5e-3)
    c_e = 2 * dm.shaft_ratio * np.sqrt(3e4 * i_eq)
    assert m.C_structure[TH_E, TH_E] == pytest.approx(c_e)
    assert m.C_structure[TH_E, TH_PZ] == pytest.approx(-c_e)
    i_eq = 0.06 * b.load.inertia / (0.06 + b.load.inertia)
    assert m.C_structure[TH_L, TH_L] == pytest.approx(2 * dm.shaft_ratio * np.sqrt(2e5 * i_eq))
    lam_p, lam_g = m.mesh.h_pinion[0, 5], m.mesh.h_gear[0, 5]
    m_e = 1 / (lam_p**2 / 1.5e-3 + lam_g**2 / 0.06)
    assert m.effective_mass == pytest.approx(m_e, rel=1e-12)
    assert m_e == pytest.approx(2.759, abs=1e-3)  # docs/formulation.md §6.2
    assert m.mesh_damping[0] == pytest.approx(2 * dm.mesh_ratio * np.sqrt(3e8 * m_e))


def test_mesh_damping_is_split_in_proportion_to_stiffness(design: Design) -> None:
    points = REF_POINT + np.array([[0, 0, -0.003], [0, 0, 0], [0, 0, 0.004]])
    mesh = mean_mesh(design, points, np.tile(REF_LOA, (3, 1)), [0.5e8, 2.0e8, 1.5e8])
    m = build_model(design, mesh)
    c_total = 2 * design.damping.mesh_ratio * np.sqrt(4e8 * m.effective_mass)
    assert m.mesh_damping.sum() == pytest.approx(c_total, rel=1e-12)
    np.testing.assert_allclose(m.mesh_damping / m.mesh_stiffness, c_total / 4e8, rtol=1e-12)


def test_modal_damping_matrix_is_diagonal_in_the_modes(design: Design) -> None:
    m = ref_model(design, model="modal", modal_ratio=0.05)
    lam, phi = scipy.linalg.eigh(m.K, m.M)
    modal = phi.T @ m.C @ phi
    omega = np.sqrt(np.clip(lam, 0, None))
    omega[0] = 0.0
    np.testing.assert_allclose(modal, np.diag(2 * 0.05 * omega), atol=1e-9 * omega[-1])
    np.testing.assert_array_equal(m.C_mesh, 0.0)
    np.testing.assert_array_equal(m.mesh_damping, 0.0)


def test_empty_mesh_is_rejected(design: Design) -> None:
    mesh = mean_mesh(design, REF_POINT[None], REF_LOA[None], [0.0])
    with pytest.raises(SolverInputError, match="positive stiffness"):
        build_model(design, mesh)


# ----------------------------------------------------------------------------------------------
# §7.10 static balance
# ----------------------------------------------------------------------------------------------

def _check_body_balance(design: Design, s: Any, mesh: MeanMesh) -> None:
    """Support force and moment balance the mesh forces and the shaft torque on each body."""
    f = s.mesh_force
    net = f @ mesh.line_of_action
    scale = np.linalg.norm(net)
    np.testing.assert_allclose(s.pinion_bearing_force, net, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_allclose(s.gear_bearing_force, -net, rtol=1e-9, atol=1e-12 * scale)
    for frame, sign, torque, moment in (
        (design.frames.pinion, 1.0, s.pinion_torque, s.pinion_bearing_moment),
        (design.frames.gear, -1.0, -s.load_torque, s.gear_bearing_moment),
    ):
        arm = mesh.mesh_point - frame.origin_array
        mesh_moment = sign * (f[:, None] * np.cross(arm, mesh.line_of_action)).sum(axis=0)
        expected = mesh_moment - torque * frame.axes[:, 2]
        np.testing.assert_allclose(moment, expected, rtol=1e-9,
                                   atol=1e-9 * np.linalg.norm(mesh_moment))


def test_static_balance_single_point(design: Design) -> None:
    """§7.10: F̄ = T_e/λ_pz, T_L = F̄ λ_gz, reactions +F̄ L on the pinion and −F̄ L on the gear
    (the support forces balance the mesh forces −F̄ L and +F̄ L)."""
    mesh = constant_mesh(design)
    s = static_equilibrium(build_model(design, mesh))
    lam_p, lam_g = mesh.h_pinion[0, 5], mesh.h_gear[0, 5]
    assert s.total_mesh_force == pytest.approx(300.0 / lam_p, rel=1e-9)
    assert s.total_mesh_force == pytest.approx(14.94e3, rel=1e-3)  # docs/formulation.md §6.2
    assert s.load_torque == pytest.approx(s.total_mesh_force * lam_g, rel=1e-9)
    assert s.approach[0] == pytest.approx(s.total_mesh_force / 3e8, rel=1e-9)
    assert s.displacement[TH_L] == 0.0
    assert s.equation_residual < 1e-12 and s.balance_residual < 1e-12
    _check_body_balance(design, s, mesh)
    light = static_equilibrium(build_model(design, mesh), pinion_torque=50.0)
    assert light.total_mesh_force == pytest.approx(s.total_mesh_force / 6, rel=1e-9)


def test_static_balance_multi_point_with_unloaded_te(design: Design) -> None:
    """§7.10 / §3.4 for pairs with different λ_gz/λ_pz and TEs: θ_L pinned gives the consistent
    T_L = Σ F_j λ_gz,j and a residual at round-off."""
    off = np.array([[0.0, 0.0, -0.006], [0.0, 0.0, 0.0], [0.002, 0.0, 0.007]])
    loas = REF_LOA + np.array([[0.0, 0.0, 0.0], [0.001, -0.001, 0.002], [-0.002, 0.0, 0.001]])
    loas /= np.linalg.norm(loas, axis=1, keepdims=True)
    mesh = mean_mesh(design, REF_POINT + off, loas, [0.8e8, 1.5e8, 0.7e8],
                     te_unloaded=[3e-6, 0.0, -2e-6])
    m = build_model(design, mesh)
    s = static_equilibrium(m, pinion_torque=200.0)
    assert s.mesh_force @ mesh.h_pinion[:, 5] == pytest.approx(200.0, rel=1e-10)
    assert s.load_torque == pytest.approx(s.mesh_force @ mesh.h_gear[:, 5], rel=1e-10)
    np.testing.assert_allclose(s.mesh_force, mesh.stiffness * (s.approach - mesh.te_unloaded),
                               rtol=1e-12)
    assert s.equation_residual < 1e-12 and s.balance_residual < 1e-12
    _check_body_balance(design, s, mesh)


# ----------------------------------------------------------------------------------------------
# §7.15 identical pairs equal the single point (matrix level)
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("damping_model", ["element", "modal"])
def test_identical_pairs_give_the_single_point_matrices(damping_model: str) -> None:
    d = design_with(damping={"model": damping_model})
    single = build_model(d, constant_mesh(d))
    multi = build_model(d, split_mesh(d, 4))
    for name in ("K", "C", "K_mesh", "C_mesh"):
        a, b = getattr(multi, name), getattr(single, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(single.K if name[0]
                                                                           == "K" else single.C)))
    assert multi.mesh_damping.sum() == pytest.approx(single.mesh_damping.sum(), rel=1e-12)
    s_single = static_equilibrium(single)
    s_multi = static_equilibrium(multi)
    np.testing.assert_allclose(s_multi.displacement, s_single.displacement, rtol=1e-10,
                               atol=1e-14)
    assert s_multi.total_mesh_force == pytest.approx(s_single.total_mesh_force, rel=1e-12)
