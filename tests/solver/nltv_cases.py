"""Cases and helpers shared by the NLTV tests (docs/formulation.md §3.3–§5, §7.11–§7.18).

Hand-built meshes and systems (a three-interface mean mesh, a torsional single-DOF reduction
of the 14-DOF model, free bodies), signal analysis of a :class:`SteadyState` over its integer
recorded cycles, the shifted backlash function and its potential, and the single-term harmonic
balance of docs/formulation.md §5. Nothing here asserts: the tests do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import fsolve

from solver.design import Design
from solver.geometry import directional_vector
from solver.mesh_params import MeanMesh, constant_mesh
from solver.model import TH_E, TH_GZ, TH_L, TH_PZ, build_model, static_equilibrium
from solver.nltv.contact import contact_force_array
from solver.nltv.steady import SteadyState, solve_point
from solver.nltv.system import NltvOptions, NltvSystem, build_nltv_system

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


# --------------------------------------------------------------------------------------------
# Designs and meshes
# --------------------------------------------------------------------------------------------


def with_damping(design: Design, **ratios: float) -> Design:
    """A copy of ``design`` with some damping ratios changed (e.g. ``mesh_ratio=0.01``)."""
    return design.model_copy(update={"damping": design.damping.model_copy(update=ratios)})


def undamped(design: Design) -> Design:
    """The design with every damping ratio zero (C_structure = 0 and c̄_j = 0)."""
    return with_damping(design, support_ratio=0.0, shaft_ratio=0.0, mesh_ratio=0.0)


#: Three interfaces spread over the face: mesh-point offsets along the face direction (m),
#: line-of-action tilts (added to the reference LOA, then renormalised), stiffness shares and
#: unloaded TEs.
THREE_POINT_OFFSETS = np.array([-0.006, 0.0, 0.005])
THREE_POINT_TILTS = np.array([[0.01, -0.01, 0.0], [0.0, 0.0, 0.0], [-0.008, 0.0, 0.012]])
THREE_POINT_SHARES = np.array([0.3, 0.45, 0.25])
THREE_POINT_TE = np.array([2e-6, 0.0, 4e-6])


def _face_direction(design: Design) -> FloatArray:
    """Unit direction d ⟂ L along which moving the mesh point keeps λ_gz/λ_pz = N_g/N_p.

    λ_lz = (R × L)·Z_l is linear in R, so a shift d changes the ratio iff
    d · (L × (Z_g − u Z_p)) ≠ 0, u = N_g/N_p.
    """
    assert design.mesh_constant is not None
    loa = np.asarray(design.mesh_constant.line_of_action)
    u = design.teeth.gear / design.teeth.pinion
    w = np.cross(loa, design.frames.gear.axes[:, 2] - u * design.frames.pinion.axes[:, 2])
    d = np.cross(w, loa)
    return np.asarray(d / np.linalg.norm(d), dtype=np.float64)


def three_point_mesh(design: Design) -> MeanMesh:
    """A multi-point mean mesh of three interfaces with distinct h_j, k̄_j and ē_j.

    The mesh points move across the face around the reference point (keeping λ_gz/λ_pz) and
    the lines of action tilt by about half a degree, so the h_j differ in every component
    (the tilts make the data slightly non-conjugate: the drivetrain mode gets a small genuine
    stiffness, which the model keeps). Σ k̄_j equals
    the constant mesh's k̄. ``force`` and ``te_loaded`` hold the static load share and the
    static approach h̃_jᵀq_s at the nominal torque.
    """
    single = constant_mesh(design)
    assert design.mesh_constant is not None
    point = (np.asarray(design.mesh_constant.point)
             + THREE_POINT_OFFSETS[:, None] * _face_direction(design))
    loa = np.asarray(design.mesh_constant.line_of_action) + THREE_POINT_TILTS
    loa /= np.linalg.norm(loa, axis=1, keepdims=True)
    fp, fg = design.frames.pinion, design.frames.gear
    h_p = directional_vector(point, loa, fp.origin_array, fp.axes)
    h_g = directional_vector(point, loa, fg.origin_array, fg.axes)
    mesh = MeanMesh(
        kind="multi",
        pairs=np.array([-1, 0, 1]),
        h_pinion=h_p,
        h_gear=h_g,
        stiffness=THREE_POINT_SHARES * single.total_stiffness,
        force=np.zeros(3),
        te_loaded=np.zeros(3),
        te_unloaded=THREE_POINT_TE,
        line_of_action=loa,
        mesh_point=point,
        pinion_torque=design.operating.pinion_torque,
        te_harmonics=np.zeros(0, dtype=complex),
    )
    static = static_equilibrium(build_model(design, mesh))
    return dataclasses.replace(mesh, force=static.mesh_force, te_loaded=static.approach)


# --------------------------------------------------------------------------------------------
# Systems built by replacing parts of an NltvSystem
# --------------------------------------------------------------------------------------------


def replace_system(system: NltvSystem, **changes: Any) -> NltvSystem:
    """``dataclasses.replace`` with a fresh table cache (the cache must not be shared)."""
    return dataclasses.replace(system, _cache={}, **changes)


def free_bodies(system: NltvSystem) -> NltvSystem:
    """Supports and shafts removed, no external load, no gyroscopic coupling.

    Only the mesh (and the mesh damper, if the design has one) acts between the bodies. G is
    removed because a spinning body that tilts freely precesses, which turns its tilt rates
    and so changes h̃ᵀq̇ even without any force (physics, not a defect); the check of §7.12 is
    about forces.
    """
    zero = np.zeros((14, 14))
    return replace_system(system, stiffness=zero, damping=zero, gyroscopic_unit=zero,
                          load=np.zeros(14))


@dataclass(frozen=True)
class SdofCase:
    """The 14-DOF model reduced to the torsional mesh coordinate x = λ_pz θ_pz − λ_gz θ_gz − e.

    m_e ẍ + c ẋ + k f(x) = F̄ + m_e ω² a cos ωt   (TE e = a cos ωt; c ẋ ungated)
    """

    system: NltvSystem
    stiffness: float
    damping: float
    effective_mass: float
    mean_force: float
    backlash: float
    te_amplitude: float


def torsional_sdof(design: Design, te_amplitude: float, pinion_torque: float) -> SdofCase:
    """A single-DOF mesh oscillator inside the 14-DOF machinery.

    The mesh acts only on θ_pz and θ_gz (h_p = [0₅, λ_pz], h_g = [0₅, λ_gz]), so the
    translations and tilts carry no mesh force and stay at rest; the shafts are removed and the
    torques T_e = F̄ λ_pz, T_L = F̄ λ_gz act on the pinion and gear directly, so the relative
    coordinate x obeys m_e ẍ = F̄ − F − m_e ë with m_e = (λ_pz²/I_pz + λ_gz²/I_gz)⁻¹ exactly.
    """
    single = constant_mesh(design)
    h_p = np.zeros((1, 6))
    h_g = np.zeros((1, 6))
    h_p[0, 5] = single.h_pinion[0, 5]
    h_g[0, 5] = single.h_gear[0, 5]
    mesh = dataclasses.replace(single, h_pinion=h_p, h_gear=h_g)
    base = build_nltv_system(design, mesh, te_amplitude=np.array([te_amplitude + 0j]),
                             pinion_torque=pinion_torque)
    k_s = base.stiffness.copy()
    c_s = base.damping.copy()
    for i in (TH_PZ, TH_GZ, TH_E, TH_L):
        k_s[i, :] = k_s[:, i] = 0.0
        c_s[i, :] = c_s[:, i] = 0.0
    lam_p, lam_g = h_p[0, 5], h_g[0, 5]
    k = float(mesh.stiffness[0])
    mean_force = pinion_torque / lam_p
    load = np.zeros(14)
    load[TH_PZ] = pinion_torque
    load[TH_GZ] = -mean_force * lam_g
    q_s = np.zeros(14)
    q_s[TH_PZ] = mean_force / k / lam_p
    k_total = k_s + base.model.K_mesh
    omega_max = float(np.sqrt(np.max(np.abs(np.linalg.eigvals(base.minv[:, None] * k_total)))))
    system = replace_system(base, stiffness=k_s, damping=c_s, load=load,
                            static_state=np.concatenate([q_s, np.zeros(14)]),
                            energy_matrix=k_total, omega_max=omega_max)
    return SdofCase(system=system, stiffness=k, damping=float(base.model.mesh_damping[0]),
                    effective_mass=base.model.effective_mass, mean_force=mean_force,
                    backlash=base.backlash, te_amplitude=te_amplitude)


# --------------------------------------------------------------------------------------------
# Signals of a steady state
# --------------------------------------------------------------------------------------------


def approach(system: NltvSystem, steady: SteadyState) -> FloatArray:
    """x_j = h̃_j(φ)ᵀq − e_j(φ) at every recorded step start, shape (n_rec, n_if), m."""
    tb = system.tables(steady.steps_per_cycle)
    rows = steady.roll_rows
    q = steady.state[:, :14]
    return np.asarray(np.einsum("nji,ni->nj", tb.h[rows], q) - tb.te[rows], dtype=np.float64)


def harmonic(signal: npt.ArrayLike, steady: SteadyState, order: int = 1) -> ComplexArray:
    """Complex amplitude X̂ of x(t) = Re{X̂ e^{i n ω_m t}} over the integer recorded cycles.

    A plain DFT bin (no window) of the samples at the step starts, t from the start of the
    recording, where the TE phase is zero. ``signal`` has the samples on axis 0.
    """
    x = np.asarray(signal)
    t = steady.time
    rot = np.exp(-2j * np.pi * order * steady.mesh_frequency_hz * t)
    shape = (-1,) + (1,) * (x.ndim - 1)
    return np.asarray(2.0 * np.mean(x * rot.reshape(shape), axis=0), dtype=np.complex128)


def dynamic_rms(signal: npt.ArrayLike) -> float:
    """RMS of a signal minus its mean over the recorded (integer) cycles."""
    x = np.asarray(signal, dtype=np.float64)
    return float(np.sqrt(np.mean((x - x.mean()) ** 2)))


def continuation(system: NltvSystem, frequencies: Iterable[float], options: NltvOptions,
                 y0: FloatArray | None = None) -> list[SteadyState]:
    """Solve the points in order, each starting from the previous point's final state."""
    out: list[SteadyState] = []
    for f in frequencies:
        steady = solve_point(system, float(f), options, y0=y0)
        y0 = steady.final_state
        out.append(steady)
    return out


# --------------------------------------------------------------------------------------------
# Backlash function and single-term HBM (docs/formulation.md §3.3, §5)
# --------------------------------------------------------------------------------------------


def backlash_force(x: npt.ArrayLike, backlash: float) -> FloatArray:
    """Shifted backlash function f(x): x (drive contact), 0 (gap), x + B (back contact); the
    solver's contact law with k = 1 and c = 0 (:mod:`solver.nltv.contact`)."""
    return contact_force_array(x, 0.0, 1.0, 0.0, backlash, True)


def backlash_energy(x: npt.ArrayLike, backlash: float) -> FloatArray:
    """V(x) with V' = f: ½x² (drive), 0 (gap), ½(x + B)² (back); V = ½ f(x)²."""
    return np.asarray(0.5 * backlash_force(x, backlash) ** 2, dtype=np.float64)


def _ramp_terms(u: float, amplitude: float) -> tuple[float, float]:
    """R₀ and R₁ of docs/formulation.md §5 for u + A cos θ (mean and first cosine harmonic of
    the ramp)."""
    theta = float(np.arccos(np.clip(-u / amplitude, -1.0, 1.0)))
    r0 = (u * theta + amplitude * np.sin(theta)) / np.pi
    r1 = (u * np.sin(theta) + amplitude * theta) / np.pi
    return r0, r1


def describing_function(x_mean: float, amplitude: float, backlash: float) -> tuple[float, float]:
    """(f₀, f₁): mean and first cosine harmonic of f(x_m + A cos θ), the closed form of
    docs/formulation.md §5."""
    a0, a1 = _ramp_terms(x_mean, amplitude)
    b0, b1 = _ramp_terms(-x_mean - backlash, amplitude)
    return a0 - b0, a1 + b1


def single_term_hbm(case: SdofCase, omega: float, guess: tuple[float, float]
                    ) -> tuple[float, float, float]:
    """Solve k f₀ = F̄ and [(k f₁/A − m ω²)² + (c ω)²] A² = F_a² for (x_m, A), from ``guess``.

    F_a = m_e ω² a: the TE enters the relative coordinate as the inertial force −m_e ë.
    Returns (x_m, A, residual): the residual is the larger relative error of the two equations
    at the solution (fsolve's own flag is unreliable at an exact start).
    """
    k, c, m = case.stiffness, case.damping, case.effective_mass
    force_amp = m * omega**2 * case.te_amplitude
    scale = 1e-6

    def equations(p: FloatArray) -> list[float]:
        xm, amp = p[0] * scale, abs(p[1]) * scale
        f0, f1 = describing_function(xm, amp, case.backlash)
        dyn = np.hypot(k * f1 / amp - m * omega**2, c * omega) * amp
        return [(k * f0 - case.mean_force) / case.mean_force, (dyn - force_amp) / force_amp]

    sol = fsolve(equations, np.array(guess) / scale, xtol=1e-13, full_output=True)[0]
    residual = float(np.max(np.abs(equations(sol))))
    return float(sol[0] * scale), float(abs(sol[1]) * scale), residual
