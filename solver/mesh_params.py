"""Mesh parameters: per-roll-angle tables (time-varying) and their time averages.

A mesh *interface* is one force element between pinion and gear: the whole mesh for the
single-point model, one engaged tooth pair (a "slot") for the multi-point model. Each has a mesh
point R, a line of action L (unit, along the force on the gear), directional vectors h_p, h_g
(docs/formulation.md §3.2), a stiffness k along L and translational transmission errors e along L.

Shapes: ``n_roll`` roll angles over one mesh cycle, ``n_if`` interfaces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.geometry import directional_vector
from solver.readonly import readonly
from solver.vocabulary import MeshModel

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class MeanMesh:
    """Time-averaged (mesh-cycle mean) parameters of each interface, for LTI analysis.

    Attributes
    ----------
    kind : {"single", "multi"}
    pairs : ndarray of int, shape (n_if,)
        Tooth-pair label of each interface (0 for the single-point interface).
    h_pinion, h_gear : ndarray, shape (n_if, 6)
        Mean directional vectors [n; λ] in the pinion and gear frames (λ in m).
    stiffness : ndarray, shape (n_if,), N/m
        Mean mesh stiffness k̄_j along L̄_j (zero where a slot is never in contact).
    force : ndarray, shape (n_if,), N
        Mean quasi-static mesh force F̄_j.
    te_loaded, te_unloaded : ndarray, shape (n_if,), m
        Mean translational loaded and unloaded TE.
    line_of_action : ndarray, shape (n_if, 3)
        Mean unit line of action in the global frame.
    mesh_point : ndarray, shape (n_if, 3), m
        Mean mesh point in the global frame.
    pinion_torque : float, N·m
        Torque at which the parameters were synthesized.
    te_harmonics : ndarray of complex, shape (n_h,), rad
        Fourier coefficients Δθ̂_g^(n), n = 0 … n_h − 1, of the gear-referred loaded angular TE over
        one mesh cycle, such that Δθ_g(φ) = Re Σ_n Δθ̂^(n) exp(i n N_p φ) (index 0 is the mean).
        Empty for a constant mesh.
    """

    kind: MeshModel
    pairs: IntArray
    h_pinion: FloatArray
    h_gear: FloatArray
    stiffness: FloatArray
    force: FloatArray
    te_loaded: FloatArray
    te_unloaded: FloatArray
    line_of_action: FloatArray
    mesh_point: FloatArray
    pinion_torque: float
    te_harmonics: ComplexArray

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in (
            "h_pinion",
            "h_gear",
            "stiffness",
            "force",
            "te_loaded",
            "te_unloaded",
            "line_of_action",
            "mesh_point",
        ):
            set_(self, name, readonly(getattr(self, name)))
        set_(self, "pairs", readonly(self.pairs, np.int64))
        set_(self, "te_harmonics", readonly(self.te_harmonics, np.complex128))
        n = self.pairs.shape[0]
        expected = {
            "h_pinion": (n, 6),
            "h_gear": (n, 6),
            "stiffness": (n,),
            "force": (n,),
            "te_loaded": (n,),
            "te_unloaded": (n,),
            "line_of_action": (n, 3),
            "mesh_point": (n, 3),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"MeanMesh.{name} must have shape {shape}, got {getattr(self, name).shape}"
                )

    @property
    def n_interfaces(self) -> int:
        return int(self.pairs.shape[0])

    @property
    def total_stiffness(self) -> float:
        """Σ_j k̄_j, N/m."""
        return float(np.sum(self.stiffness))


def constant_mesh(design: Design) -> MeanMesh:
    """Single-point constant mesh from the design's ``mesh_constant`` block.

    The mean force is the static force F̄ = T_p / λ_pz at the design's nominal pinion torque; the
    TEs are zero.

    Raises
    ------
    ValueError
        If the design has no ``mesh_constant`` block.

    Examples
    --------
    >>> from solver.reference import reference_design
    >>> m = constant_mesh(reference_design())
    >>> round(float(m.h_pinion[0, 5]) * 1e3, 3), round(float(m.h_gear[0, 5]) * 1e3, 3)
    (20.087, 74.87)
    """
    mc = design.mesh_constant
    if mc is None:
        raise ValueError(f"design {design.name!r} has no mesh_constant block")
    fp, fg = design.frames.pinion, design.frames.gear
    loa = np.array(mc.line_of_action) / np.linalg.norm(mc.line_of_action)  # exactly unit
    h_p = directional_vector(mc.point, loa, fp.origin_array, fp.axes)
    h_g = directional_vector(mc.point, loa, fg.origin_array, fg.axes)
    force = design.operating.pinion_torque / h_p[5]
    return MeanMesh(
        kind="single",
        pairs=np.zeros(1, dtype=np.int64),
        h_pinion=h_p[None, :],
        h_gear=h_g[None, :],
        stiffness=np.array([mc.stiffness]),
        force=np.array([force]),
        te_loaded=np.zeros(1),
        te_unloaded=np.zeros(1),
        line_of_action=loa[None, :],
        mesh_point=np.array([mc.point]),
        pinion_torque=design.operating.pinion_torque,
        te_harmonics=np.zeros(0, dtype=complex),
    )


@dataclass(frozen=True, eq=False)
class MeshState:
    """Mesh parameters evaluated at arbitrary pinion roll angles (n_phi of them).

    Attributes
    ----------
    roll_angles : ndarray, shape (n_phi,), rad
    stiffness : ndarray, shape (n_phi, n_if), N/m (0 where the interface is not in contact)
    te_loaded, te_unloaded : ndarray, shape (n_phi, n_if), m
    h_pinion, h_gear : ndarray, shape (n_phi, n_if, 6)
    line_of_action : ndarray, shape (n_phi, n_if, 3)
    mesh_point : ndarray, shape (n_phi, n_if, 3), m
    force : ndarray, shape (n_phi, n_if), N (quasi-static)
    in_contact : ndarray of bool, shape (n_phi, n_if)
    """

    roll_angles: FloatArray
    stiffness: FloatArray
    te_loaded: FloatArray
    te_unloaded: FloatArray
    h_pinion: FloatArray
    h_gear: FloatArray
    line_of_action: FloatArray
    mesh_point: FloatArray
    force: FloatArray
    in_contact: npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class MeshTable:
    """Synthesized mesh parameters on the LTCA roll grid over one mesh cycle.

    Interfaces are the single mesh (``kind == "single"``, one interface labelled pair 0) or the
    tooth pairs present in the LTCA cycle (``kind == "multi"``, one interface per pair label j).
    Phasing: pair j at roll φ + Δφ is in the state pair j − 1 is in at φ (Δφ = 2π/N_p), so the
    table over one cycle defines every pair at every roll angle.

    Attributes
    ----------
    kind : {"single", "multi"}
    teeth_pinion, teeth_gear : int
    pinion_torque : float, N·m
    pairs : ndarray of int, shape (n_if,)
    roll_angles : ndarray, shape (n_roll,), rad
        Uniform over one mesh cycle, endpoint excluded.
    force_vector : ndarray, shape (n_roll, n_if, 3), N
        F_j = Σ f_i n_i over the interface's cells (global frame).
    moment : ndarray, shape (n_roll, n_if, 3), N·m
        M_j = Σ r_i × f_i n_i about the global origin.
    force : ndarray, shape (n_roll, n_if), N
        |F_j|.
    line_of_action : ndarray, shape (n_roll, n_if, 3)
        L_j = F_j / |F_j| (zero where there is no force).
    mesh_point : ndarray, shape (n_roll, n_if, 3), m
        R_j on the central axis of the cells' wrench (see ``closure``).
    dropped_couple : ndarray, shape (n_roll, n_if)
        ρ = |M·L| / |M|: the fraction of the moment a single force along L cannot carry.
    h_pinion, h_gear : ndarray, shape (n_roll, n_if, 6)
        Directional vectors [n; λ] in the pinion and gear frames.
    te_loaded, te_unloaded : ndarray, shape (n_roll, n_if), m
        Translational loaded TE e_L = λ_gz Δθ_g,L and unloaded TE e_0 = λ_gz Δθ_g,0.
    stiffness : ndarray, shape (n_roll, n_if), N/m
        Mesh stiffness per ``stiffness_definition`` (0 where not in contact).
    stiffness_secant : ndarray, shape (n_roll, n_if), N/m
        k = |F| / (e_L − e_0).
    stiffness_incremental : ndarray, shape (n_roll, n_if), N/m, or None
        ΔF / Δe_L between two load cases, when two were given.
    in_contact : ndarray of bool, shape (n_roll, n_if)
    options : dict[str, str | float]
        The modelling choices that produced the table (recorded for provenance).
    """

    kind: MeshModel
    teeth_pinion: int
    teeth_gear: int
    pinion_torque: float
    pairs: IntArray
    roll_angles: FloatArray
    force_vector: FloatArray
    moment: FloatArray
    force: FloatArray
    line_of_action: FloatArray
    mesh_point: FloatArray
    dropped_couple: FloatArray
    h_pinion: FloatArray
    h_gear: FloatArray
    te_loaded: FloatArray
    te_unloaded: FloatArray
    stiffness: FloatArray
    stiffness_secant: FloatArray
    stiffness_incremental: FloatArray | None
    in_contact: npt.NDArray[np.bool_]
    te_angular_loaded: FloatArray
    options: dict[str, str | float]

    def __post_init__(self) -> None:
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
        shape = (self.roll_angles.shape[0], self.pairs.shape[0])
        for name in (
            "force",
            "dropped_couple",
            "te_loaded",
            "te_unloaded",
            "stiffness",
            "stiffness_secant",
            "in_contact",
        ):
            if getattr(self, name).shape != shape:
                raise ValueError(f"MeshTable.{name} must have shape {shape}")

    @property
    def mesh_pitch(self) -> float:
        """Δφ = 2π / N_p, rad."""
        return 2.0 * np.pi / self.teeth_pinion

    @property
    def n_interfaces(self) -> int:
        return int(self.pairs.shape[0])

    @property
    def contact_ratio(self) -> float:
        """Loaded contact ratio: the cycle-mean number of interfaces in contact."""
        return float(np.mean(np.sum(self.in_contact, axis=1)))

    def mean(self) -> MeanMesh:
        """Time-averaged parameters per interface (docs/formulation.md §4.1).

        k̄_j is the cycle mean of k_j (zeros where out of contact). h̄_j, ē_j, L̄_j and R̄_j are
        stiffness-weighted cycle means, so that k̄_j (ē_L,j − ē_0,j) equals the cycle-mean force
        of interface j exactly, and K̄_mesh = Σ k̄_j h̄_j h̄_jᵀ is the stiffness-weighted average.
        """
        k = self.stiffness
        k_mean = k.mean(axis=0)
        w = np.divide(k, k.sum(axis=0), out=np.zeros_like(k), where=k.sum(axis=0) > 0)

        def wmean(a: FloatArray) -> FloatArray:
            return np.asarray(np.einsum("ri,ri...->i...", w, a), dtype=np.float64)

        loa = wmean(self.line_of_action)
        norm = np.linalg.norm(loa, axis=-1, keepdims=True)
        loa = np.divide(loa, norm, out=np.zeros_like(loa), where=norm > 0)
        return MeanMesh(
            kind=self.kind,
            pairs=self.pairs,
            h_pinion=wmean(self.h_pinion),
            h_gear=wmean(self.h_gear),
            stiffness=k_mean,
            force=self.force.mean(axis=0),
            te_loaded=wmean(self.te_loaded),
            te_unloaded=wmean(self.te_unloaded),
            line_of_action=loa,
            mesh_point=wmean(self.mesh_point),
            pinion_torque=self.pinion_torque,
            te_harmonics=angular_te_harmonics(
                self.te_angular_loaded, self.roll_angles, self.teeth_pinion
            ),
        )

    def evaluate(self, roll_angles: npt.ArrayLike, side: str = "right") -> MeshState:
        """Parameters at arbitrary roll angles, with tooth-pair phasing.

        Interfaces are *slots*: the result is periodic in Δφ, and interface s at roll φ holds
        the physical tooth pair ``physical_pairs(φ)[s]`` = pairs[s] + ⌊(φ − φ_0)/Δφ⌋.
        Single-point: periodic cubic spline over the cycle. Multi-point: each interface is the
        reference-pair curve (all pairs stitched into one engagement, ψ = φ − j Δφ) shifted by
        its pitch index; inside the contact window a PCHIP spline, outside zero stiffness and
        force. The window edges sit half a roll step outside the first and last sampled contact,
        so the mean time in contact matches the samples.

        Parameters
        ----------
        roll_angles : array_like, shape (n_phi,), rad
        side : {"right", "left"}
            Right limits (default), or left limits: the values just before a contact-window
            edge and, at a cycle end, the slots of the cycle that ends there.
        """
        from solver.interpolation import evaluate_table

        return evaluate_table(self, np.asarray(roll_angles, dtype=np.float64), side)


def physical_pairs(table: MeshTable, roll_angles: npt.ArrayLike) -> IntArray:
    """Physical tooth-pair label held by each slot interface, shape (n_phi, n_if).

    Slot s holds pair s during the LTCA cycle [φ_0, φ_0 + Δφ) and pair s + m during the m-th
    cycle after it (m = ⌊(φ − φ_0)/Δφ⌋): a physical pair keeps its label j while it moves from
    slot j to slot j − 1, j − 2, … through its engagement (pair j is the reference pair at
    ψ = φ − j Δφ).
    """
    phi = np.asarray(roll_angles, dtype=np.float64)
    m = np.floor((phi - table.roll_angles[0]) / table.mesh_pitch).astype(np.int64)
    return np.asarray(table.pairs[None, :] + m[:, None], dtype=np.int64)


def angular_te_harmonics(
    te: FloatArray, roll_angles: FloatArray, teeth_pinion: int, n_harmonics: int | None = None
) -> ComplexArray:
    """Fourier coefficients of a mesh-periodic angle signal sampled over one cycle.

    Returns c with x(φ) = Re Σ_n c_n exp(i n N_p φ); c_0 is the mean. Shape (n_h,), default
    n_h = n_roll // 2 + 1 (up to the Nyquist order).

    Examples
    --------
    >>> phi = np.arange(8) * (2 * np.pi / 11) / 8
    >>> c = angular_te_harmonics(3 + 2 * np.cos(11 * phi - 0.5), phi, 11)
    >>> np.round([c[0].real, abs(c[1]), np.angle(c[1])], 12).tolist()
    [3.0, 2.0, -0.5]
    """
    n = te.shape[0]
    n_h = n // 2 + 1 if n_harmonics is None else n_harmonics
    spec = np.fft.rfft(te)[:n_h] / n
    spec[1:] *= 2.0
    if n % 2 == 0 and n_h == n // 2 + 1:
        spec[-1] /= 2.0
    order = np.arange(n_h)
    phase = np.exp(-1j * order * teeth_pinion * roll_angles[0])
    return np.asarray(spec * phase, dtype=np.complex128)
