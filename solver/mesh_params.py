"""Mesh parameters: per-roll-angle tables (time-varying) and their time averages.

A mesh *interface* is one force element between pinion and gear: the whole mesh for the
single-point model, one engaged tooth pair (a "slot") for the multi-point model. Each has a mesh
point R, a line of action L (unit, along the force on the gear), directional vectors h_p, h_g
(physics.md §3.2), a stiffness k along L and translational transmission errors e along L.

Shapes: ``n_roll`` roll angles over one mesh cycle, ``n_if`` interfaces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.geometry import directional_vector

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
IntArray = npt.NDArray[np.int64]
MeshKind = Literal["single", "multi"]


def _ro(a: npt.ArrayLike, dtype: type = np.float64) -> npt.NDArray:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.flags.writeable = False
    return arr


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

    kind: MeshKind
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
        for name in ("h_pinion", "h_gear", "stiffness", "force", "te_loaded", "te_unloaded",
                     "line_of_action", "mesh_point"):
            set_(self, name, _ro(getattr(self, name)))
        set_(self, "pairs", _ro(self.pairs, np.int64))
        set_(self, "te_harmonics", _ro(self.te_harmonics, np.complex128))
        n = self.pairs.shape[0]
        expected = {"h_pinion": (n, 6), "h_gear": (n, 6), "stiffness": (n,), "force": (n,),
                    "te_loaded": (n,), "te_unloaded": (n,), "line_of_action": (n, 3),
                    "mesh_point": (n, 3)}
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"MeanMesh.{name} must have shape {shape}, got {getattr(self, name).shape}")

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
    h_p = directional_vector(mc.point, mc.line_of_action, fp.origin_array, fp.axes)
    h_g = directional_vector(mc.point, mc.line_of_action, fg.origin_array, fg.axes)
    force = design.operating.pinion_torque / h_p[5]
    return MeanMesh(
        kind="single", pairs=np.zeros(1, dtype=np.int64), h_pinion=h_p[None, :],
        h_gear=h_g[None, :], stiffness=np.array([mc.stiffness]), force=np.array([force]),
        te_loaded=np.zeros(1), te_unloaded=np.zeros(1),
        line_of_action=np.array([mc.line_of_action]), mesh_point=np.array([mc.point]),
        pinion_torque=design.operating.pinion_torque, te_harmonics=np.zeros(0, dtype=complex),
    )
