"""The 14-DOF coupled hypoid model: mass, stiffness, damping and gyroscopic matrices, and the
static equilibrium (docs/formulation.md §3).

DOF order (index constants below), components in the non-spinning body frames of
``design.frames`` (docs/formulation.md §1)::

    q = [x_p, y_p, z_p, θ_px, θ_py, θ_pz,  x_g, y_g, z_g, θ_gx, θ_gy, θ_gz,  θ_e, θ_L]

Translations in m, rotations in rad. Each mesh interface j (the whole mesh for the single-point
model, one tooth-pair slot for the multi-point model) contributes through its 14-vector
h̃_j = [h_p,j; −h_g,j; 0; 0], whose product with q is the approach of the two flanks along the
line of action (the translational DTE, docs/formulation.md §3.3).

Modelling choices (docs/formulation.md §8; docs/modelling-choices.md)
---------------------------------------------------------------------
* O_l is the centre of mass and the body axes are principal: M is diagonal.
* The engine and the load each have one rotation; the shafts are torsional springs on
  θ_e − θ_pz and θ_gz − θ_L; there is no spring to ground, so the drivetrain has one rigid mode.
* The static solution pins θ_L = 0 and takes T_L as the reaction there, which is the mean-torque
  balance T_L = Σ_j F̄_j λ̄_gz,j (docs/formulation.md §3.4) and keeps multi-point data solvable.
* Damping: see :func:`build_model` (element and modal constructions).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import overload

import numpy as np
import numpy.typing as npt
import scipy.linalg

from solver.design import Design, RigidBody, Support
from solver.errors import SolverInputError
from solver.mesh_params import MeanMesh
from solver.readonly import readonly as frozen_array

FloatArray = npt.NDArray[np.float64]

N_DOF = 14
X_P, Y_P, Z_P, TH_PX, TH_PY, TH_PZ = range(6)
X_G, Y_G, Z_G, TH_GX, TH_GY, TH_GZ = range(6, 12)
TH_E, TH_L = 12, 13
#: The pinion's and the gear's six DOFs.
PINION = slice(0, 6)
GEAR = slice(6, 12)
#: Relative size of the lowest eigenvalue of (K, M) below which it is round-off (rigid mode).
RIGID_EIGENVALUE_TOLERANCE = 1e-12
#: DOF names, in the order of q.
DOF_LABELS: tuple[str, ...] = (
    "x_p",
    "y_p",
    "z_p",
    "theta_px",
    "theta_py",
    "theta_pz",
    "x_g",
    "y_g",
    "z_g",
    "theta_gx",
    "theta_gy",
    "theta_gz",
    "theta_e",
    "theta_L",
)


@dataclass(frozen=True, eq=False)
class HypoidModel:
    """The assembled linear(ised) 14-DOF model with time-averaged mesh parameters.

    Attributes
    ----------
    design : Design
        The design the model was built from.
    mesh : MeanMesh
        The mean mesh interfaces (n_if of them).
    M : ndarray, shape (14, 14)
        Diagonal mass matrix, kg and kg·m².
    K_structure : ndarray, shape (14, 14)
        Support (body frames) plus shaft stiffness, N/m, N/rad, N·m/rad.
    K_mesh : ndarray, shape (14, 14)
        Σ_j k̄_j h̃_j h̃_jᵀ, same units as ``K_structure``.
    C_structure : ndarray, shape (14, 14)
        Support plus shaft damping (element model), or the whole modal damping matrix (modal
        model), N·s/m, N·s, N·m·s/rad.
    C_mesh : ndarray, shape (14, 14)
        Σ_j c̄_j h̃_j h̃_jᵀ (zero for the modal model, whose mesh damping is in ``C_structure``).
    h_tilde : ndarray, shape (n_if, 14)
        h̃_j = [h_p,j; −h_g,j; 0; 0] per interface (dimensionless and m).
    mesh_stiffness : ndarray, shape (n_if,), N/m
        k̄_j along L̄_j.
    mesh_damping : ndarray, shape (n_if,), N·s/m
        c̄_j along L̄_j (zero for the modal model).
    K, C : ndarray, shape (14, 14)
        Totals K_structure + K_mesh and C_structure + C_mesh.
    """

    design: Design
    mesh: MeanMesh
    M: FloatArray
    K_structure: FloatArray
    K_mesh: FloatArray
    C_structure: FloatArray
    C_mesh: FloatArray
    h_tilde: FloatArray
    mesh_stiffness: FloatArray
    mesh_damping: FloatArray
    K: FloatArray = field(init=False)
    C: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        n_if = self.mesh.n_interfaces
        shapes = {
            "M": (N_DOF, N_DOF),
            "K_structure": (N_DOF, N_DOF),
            "K_mesh": (N_DOF, N_DOF),
            "C_structure": (N_DOF, N_DOF),
            "C_mesh": (N_DOF, N_DOF),
            "h_tilde": (n_if, N_DOF),
            "mesh_stiffness": (n_if,),
            "mesh_damping": (n_if,),
        }
        for name, shape in shapes.items():
            arr = frozen_array(getattr(self, name))
            if arr.shape != shape:
                raise ValueError(f"HypoidModel.{name} must have shape {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "K", frozen_array(self.K_structure + self.K_mesh))
        object.__setattr__(self, "C", frozen_array(self.C_structure + self.C_mesh))

    @property
    def n_interfaces(self) -> int:
        """Number of mesh interfaces n_if."""
        return self.mesh.n_interfaces

    @property
    def speed_ratio(self) -> float:
        """Ω_g / Ω_p = N_p / N_g, dimensionless."""
        return self.design.teeth.pinion / self.design.teeth.gear

    @property
    def lambda_pz_mean(self) -> float:
        """Stiffness-weighted mean pinion rotation radius Σ k̄_j λ_pz,j / Σ k̄_j, m."""
        return _stiffness_weighted(self.mesh, self.mesh.h_pinion[:, 5])

    @property
    def lambda_gz_mean(self) -> float:
        """Stiffness-weighted mean gear rotation radius Σ k̄_j λ_gz,j / Σ k̄_j, m."""
        return _stiffness_weighted(self.mesh, self.mesh.h_gear[:, 5])

    @property
    def effective_mass(self) -> float:
        """Torsional mesh effective mass m_e = (λ̄_pz²/I_pz + λ̄_gz²/I_gz)⁻¹, kg."""
        return _effective_mass(self.design, self.mesh)

    @property
    def mean_line_of_action(self) -> FloatArray:
        """Stiffness-weighted mean line of action, renormalised, shape (3,), global frame."""
        w = self.mesh.stiffness / self.mesh.total_stiffness
        loa = w @ self.mesh.line_of_action
        return np.asarray(loa / np.linalg.norm(loa), dtype=np.float64)

    def gyroscopic(self, pinion_speed: float) -> FloatArray:
        """Gyroscopic matrix G(Ω_p), shape (14, 14), N·m·s/rad; skew-symmetric.

        Block I_lz Ω_l [[0, 1], [−1, 0]] on (θ_lx, θ_ly) for the pinion (Ω_p) and the gear
        (Ω_g = Ω_p N_p/N_g), both spinning about their +Z_l axes (docs/formulation.md §3.1).

        Parameters
        ----------
        pinion_speed : float
            Nominal pinion speed Ω_p, rad/s.
        """
        b = self.design.bodies
        g = np.zeros((N_DOF, N_DOF))
        for (ix, iy), spin in (
            ((TH_PX, TH_PY), b.pinion.inertia[2] * pinion_speed),
            ((TH_GX, TH_GY), b.gear.inertia[2] * pinion_speed * self.speed_ratio),
        ):
            g[ix, iy] = spin
            g[iy, ix] = -spin
        return g

    @overload
    def mesh_frequency_to_pinion_speed(self, mesh_frequency_hz: float) -> float: ...

    @overload
    def mesh_frequency_to_pinion_speed(self, mesh_frequency_hz: FloatArray) -> FloatArray: ...

    def mesh_frequency_to_pinion_speed(
        self, mesh_frequency_hz: float | FloatArray
    ) -> float | FloatArray:
        """Pinion speed Ω_p = 2π f_m / N_p, rad/s, for a mesh frequency f_m in Hz (any shape)."""
        return 2.0 * np.pi * mesh_frequency_hz / self.design.teeth.pinion


def _stiffness_weighted(mesh: MeanMesh, values: FloatArray) -> float:
    return float(mesh.stiffness @ values / mesh.total_stiffness)


def _effective_mass(design: Design, mesh: MeanMesh) -> float:
    lam_p = _stiffness_weighted(mesh, mesh.h_pinion[:, 5])
    lam_g = _stiffness_weighted(mesh, mesh.h_gear[:, 5])
    b = design.bodies
    return 1.0 / (lam_p**2 / b.pinion.inertia[2] + lam_g**2 / b.gear.inertia[2])


def _body_mass(body: RigidBody) -> FloatArray:
    return np.array([body.mass] * 3 + list(body.inertia), dtype=np.float64)


def mass_matrix(design: Design) -> FloatArray:
    """Diagonal mass matrix M, shape (14, 14), kg and kg·m² (O_l at the centre of mass)."""
    b = design.bodies
    return np.diag(
        np.concatenate(
            [
                _body_mass(b.pinion),
                _body_mass(b.gear),
                [b.engine.inertia, b.load.inertia],
            ]
        )
    )


def _spring(i: int, j: int, k: float) -> FloatArray:
    """A spring k on q_i − q_j, shape (14, 14)."""
    out = np.zeros((N_DOF, N_DOF))
    out[[i, j], [i, j]] = k
    out[[i, j], [j, i]] = -k
    return out


def _shafts(engine: float, load: float) -> FloatArray:
    """Engine↔pinion (θ_e − θ_pz) plus gear↔load (θ_gz − θ_L) elements of values engine, load."""
    return _spring(TH_E, TH_PZ, engine) + _spring(TH_GZ, TH_L, load)


def structure_stiffness(design: Design) -> FloatArray:
    """K_structure, shape (14, 14): blkdiag(K_p^b, K_g^b, 0, 0) plus the two shaft springs.

    The support matrices are those of ``design.supports.*.matrix()``, in the body frames.
    """
    k = np.zeros((N_DOF, N_DOF))
    k[PINION, PINION] = design.supports.pinion.matrix()
    k[GEAR, GEAR] = design.supports.gear.matrix()
    s = design.shafts
    return k + _shafts(s.engine_to_pinion.torsional_stiffness, s.gear_to_load.torsional_stiffness)


def h_tilde(mesh: MeanMesh) -> FloatArray:
    """h̃_j = [h_p,j; −h_g,j; 0; 0] per interface, shape (n_if, 14)."""
    out = np.zeros((mesh.n_interfaces, N_DOF))
    out[:, PINION] = mesh.h_pinion
    out[:, GEAR] = -mesh.h_gear
    return out


def _interface_sum(h: FloatArray, weights: FloatArray) -> FloatArray:
    """Σ_j w_j h̃_j h̃_jᵀ, shape (14, 14)."""
    return np.asarray(np.einsum("j,ja,jb->ab", weights, h, h), dtype=np.float64)


def _support_damping(mass: FloatArray, stiffness: FloatArray, ratio: float) -> FloatArray:
    """C_b = 2ζ M^½ sqrtm(M^-½ K M^-½) M^½ for one supported body, shape (6, 6).

    Every undamped mode of the body on its own support gets the ratio ζ; for a diagonal K it is
    2ζ√(k m) per DOF (zero on θz, which has no support stiffness).
    """
    s = np.sqrt(mass)
    lam, vec = np.linalg.eigh(stiffness / np.outer(s, s))
    root = (vec * np.sqrt(np.clip(lam, 0.0, None))) @ vec.T
    return np.asarray(2.0 * ratio * root * np.outer(s, s), dtype=np.float64)


def _element_damping(design: Design, mesh: MeanMesh) -> tuple[FloatArray, FloatArray]:
    """(C_structure (14, 14), c̄_j (n_if,)) of the element damping construction."""
    d, b, s = design.damping, design.bodies, design.shafts
    c = np.zeros((N_DOF, N_DOF))
    for sl, body, support in (
        (PINION, b.pinion, design.supports.pinion),
        (GEAR, b.gear, design.supports.gear),
    ):
        c[sl, sl] = _support_damping(_body_mass(body), support.matrix(), d.support_ratio)

    def series(i1: float, i2: float) -> float:
        return i1 * i2 / (i1 + i2)

    i_engine = series(b.engine.inertia, b.pinion.inertia[2])
    i_load = series(b.gear.inertia[2], b.load.inertia)
    c += _shafts(
        2.0 * d.shaft_ratio * np.sqrt(s.engine_to_pinion.torsional_stiffness * i_engine),
        2.0 * d.shaft_ratio * np.sqrt(s.gear_to_load.torsional_stiffness * i_load),
    )
    c_total = 2.0 * d.mesh_ratio * np.sqrt(mesh.total_stiffness * _effective_mass(design, mesh))
    return c, c_total * mesh.stiffness / mesh.total_stiffness


def undamped_modes(K: FloatArray, M: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Undamped modes of (K, M): ω_r, shape (14,), rad/s, ascending, and Φ, shape (14, 14).

    Φ is mass-normalised (ΦᵀMΦ = I), columns are modes. Negative round-off is clipped, and a
    lowest eigenvalue below ``RIGID_EIGENVALUE_TOLERANCE`` × the largest is round-off of the
    rigid drivetrain mode and reported as exactly 0. (Multi-point pairs whose ratios
    λ_gz,j/λ_pz,j differ, i.e. non-conjugate data, give that mode a genuine small stiffness,
    which is kept.)
    """
    lam, phi = scipy.linalg.eigh(K, M)
    lam = np.clip(lam, 0.0, None)
    if lam[0] <= RIGID_EIGENVALUE_TOLERANCE * lam[-1]:
        lam[0] = 0.0
    return np.sqrt(lam), np.asarray(phi, dtype=np.float64)


def modal_damping(K: FloatArray, M: FloatArray, ratio: float) -> FloatArray:
    """C = M Φ diag(2 ζ ω_r) Φᵀ M from the undamped modes of (K, M), shape (14, 14).

    Φ is mass-normalised (ΦᵀMΦ = I). The lowest mode is the rigid drivetrain mode and gets zero
    damping, also where non-conjugate multi-point data leave it a small stiffness (a damper on
    the mean drivetrain rotation would act as a drag on the spin).
    """
    omega, phi = undamped_modes(K, M)
    omega[0] = 0.0
    mp = M @ phi
    return np.asarray((mp * (2.0 * ratio * omega)) @ mp.T, dtype=np.float64)


def build_model(design: Design, mesh: MeanMesh) -> HypoidModel:
    """Assemble the 14-DOF model from a design and its mean mesh interfaces.

    Damping follows ``design.damping.model``:

    * ``"element"`` (docs/formulation.md §3.1 b):
      supports C_b = 2ζ_s M_b^½ sqrtm(M_b^-½ K_b M_b^-½) M_b^½ with M_b = diag(m, m, m, I_x,
      I_y, I_z) of the body (2ζ_s√(k m) per DOF for a diagonal K_b; a full 6×6 K_b is
      handled); shafts c = 2ζ_sh√(k I_eq) with I_eq the series inertia I_e I_pz/(I_e + I_pz)
      (engine shaft) and I_gz I_L/(I_gz + I_L) (load shaft); mesh c_total = 2ζ_m√(k̄_total m_e)
      with m_e = (λ̄_pz²/I_pz + λ̄_gz²/I_gz)⁻¹ from the stiffness-weighted mean λ's, split as
      c̄_j = c_total k̄_j/k̄_total, so that Σ c̄_j = c_total and n identical pairs equal the
      single-point mesh (docs/formulation.md §7.15).
    * ``"modal"`` (docs/formulation.md §3.1 a): C = M Φ diag(2 ζ ω_r) Φᵀ M from the undamped
      modes of (K_structure + K_mesh, M), ζ = ``design.damping.modal``, zero for the rigid mode.
      This C holds the mesh damping too, so ``C_mesh`` and ``mesh_damping`` are zero: in the NLTV
      analysis it then stays active during tooth separation.

    Parameters
    ----------
    design : Design
        Bodies, supports, shafts, damping and teeth.
    mesh : MeanMesh
        Mean mesh interfaces (n_if ≥ 1) with Σ k̄_j > 0.

    Returns
    -------
    HypoidModel

    Raises
    ------
    SolverInputError
        If the mesh has no interface or no stiffness.

    Examples
    --------
    >>> from solver.reference import reference_design
    >>> from solver.mesh_params import constant_mesh
    >>> d = reference_design()
    >>> m = build_model(d, constant_mesh(d))
    >>> m.K.shape, m.h_tilde.shape
    ((14, 14), (1, 14))
    """
    if mesh.n_interfaces == 0 or not mesh.total_stiffness > 0.0:
        raise SolverInputError(
            f"mesh: needs at least one interface with positive stiffness "
            f"(n_if={mesh.n_interfaces}, total stiffness={mesh.total_stiffness} N/m)"
        )
    if np.any(mesh.stiffness < 0.0):
        raise SolverInputError(f"mesh.stiffness: must be ≥ 0, got {mesh.stiffness.tolist()}")
    m = mass_matrix(design)
    k_s = structure_stiffness(design)
    h = h_tilde(mesh)
    k_m = _interface_sum(h, mesh.stiffness)
    if design.damping.model == "element":
        c_s, c_j = _element_damping(design, mesh)
    else:
        c_s, c_j = modal_damping(k_s + k_m, m, design.damping.modal), np.zeros(mesh.n_interfaces)
    return HypoidModel(
        design=design,
        mesh=mesh,
        M=m,
        K_structure=k_s,
        K_mesh=k_m,
        C_structure=c_s,
        C_mesh=_interface_sum(h, c_j),
        h_tilde=h,
        mesh_stiffness=mesh.stiffness,
        mesh_damping=c_j,
    )


def external_load(pinion_torque: float, load_torque: float) -> FloatArray:
    """Q_ext = [0₆; 0₆; T_e; −T_L], shape (14,), N·m (docs/formulation.md §3.4).

    Parameters
    ----------
    pinion_torque : float
        Engine drive torque T_e on θ_e, N·m.
    load_torque : float
        Load torque T_L resisting on θ_L, N·m.
    """
    q = np.zeros(N_DOF)
    q[TH_E] = pinion_torque
    q[TH_L] = -load_torque
    return q


@dataclass(frozen=True, eq=False)
class StaticSolution:
    """Static equilibrium under the mean torques, θ_L pinned to 0.

    Attributes
    ----------
    displacement : ndarray, shape (14,)
        q_s, m and rad.
    approach : ndarray, shape (n_if,), m
        h̃_jᵀ q_s, the static approach (compression) along each L̄_j.
    mesh_force : ndarray, shape (n_if,), N
        F_j = k̄_j (h̃_jᵀ q_s − ē_j).
    total_mesh_force : float, N
        F̄ = Σ_j F_j.
    pinion_torque, load_torque : float, N·m
        T_e (input) and T_L = Σ_j F_j λ̄_gz,j (the reaction at the pinned θ_L).
    pinion_bearing_force, gear_bearing_force : ndarray, shape (3,), N
        Force of the support on the body, global frame.
    pinion_bearing_moment, gear_bearing_moment : ndarray, shape (3,), N·m
        Moment of the support on the body about O_l, global frame.
    equation_residual : float
        ‖K q_s − Q_ext − Σ k̄_j ē_j h̃_j‖ / ‖Q_ext + Σ k̄_j ē_j h̃_j‖ over all 14 equations
        (dimensionless; the rows mix N and N·m as the equations do).
    balance_residual : float
        |T_e − Σ_j F_j λ̄_pz,j| / T_e, the pinion mean-torque balance (dimensionless).
    """

    displacement: FloatArray
    approach: FloatArray
    mesh_force: FloatArray
    total_mesh_force: float
    pinion_torque: float
    load_torque: float
    pinion_bearing_force: FloatArray
    pinion_bearing_moment: FloatArray
    gear_bearing_force: FloatArray
    gear_bearing_moment: FloatArray
    equation_residual: float
    balance_residual: float

    def __post_init__(self) -> None:
        for name in (
            "displacement",
            "approach",
            "mesh_force",
            "pinion_bearing_force",
            "pinion_bearing_moment",
            "gear_bearing_force",
            "gear_bearing_moment",
        ):
            object.__setattr__(self, name, frozen_array(getattr(self, name)))


def _bearing_reaction(
    support: Support, q: FloatArray, axes: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Support force and moment on one body (q: its 6 DOFs), each shape (3,), global frame."""
    r = -support.matrix() @ q
    return axes @ r[:3], axes @ r[3:]


def static_equilibrium(model: HypoidModel, pinion_torque: float | None = None) -> StaticSolution:
    """Static equilibrium K q_s = Q_ext + Σ_j k̄_j ē_j h̃_j (docs/formulation.md §3.4).

    The rigid drivetrain mode is removed by pinning θ_L = 0; the remaining 13 equations are
    solved, and the load torque is the reaction at θ_L, T_L = Σ_j F_j λ̄_gz,j, which is the
    mean-torque balance that makes the full system solvable (T_L = F̄ λ̄_gz for a single point).

    Parameters
    ----------
    model : HypoidModel
    pinion_torque : float, optional
        Engine torque T_e, N·m; default ``design.operating.pinion_torque``.

    Returns
    -------
    StaticSolution

    Examples
    --------
    >>> from solver.reference import reference_design
    >>> from solver.mesh_params import constant_mesh
    >>> d = reference_design()
    >>> s = static_equilibrium(build_model(d, constant_mesh(d)))
    >>> round(s.total_mesh_force), round(s.load_torque, 1)
    (14935, 1118.2)
    """
    t_e = model.design.operating.pinion_torque if pinion_torque is None else float(pinion_torque)
    mesh = model.mesh
    f_te = model.h_tilde.T @ (mesh.stiffness * mesh.te_unloaded)
    rhs = external_load(t_e, 0.0) + f_te
    free = np.arange(N_DOF) != TH_L
    q = np.zeros(N_DOF)
    q[free] = np.linalg.solve(model.K[np.ix_(free, free)], rhs[free])
    t_l = float(-(model.K @ q)[TH_L])
    approach = model.h_tilde @ q
    force = mesh.stiffness * (approach - mesh.te_unloaded)
    load = external_load(t_e, t_l) + f_te
    residual = float(np.linalg.norm(model.K @ q - load) / np.linalg.norm(load))
    frames, supports = model.design.frames, model.design.supports
    fp, mp = _bearing_reaction(supports.pinion, q[PINION], frames.pinion.axes)
    fg, mg = _bearing_reaction(supports.gear, q[GEAR], frames.gear.axes)
    return StaticSolution(
        displacement=q,
        approach=approach,
        mesh_force=force,
        total_mesh_force=float(np.sum(force)),
        pinion_torque=t_e,
        load_torque=t_l,
        pinion_bearing_force=fp,
        pinion_bearing_moment=mp,
        gear_bearing_force=fg,
        gear_bearing_moment=mg,
        equation_residual=residual,
        balance_residual=float(abs(t_e - force @ mesh.h_pinion[:, 5]) / t_e),
    )
