"""Smooth interpolation of a :class:`~solver.mesh_params.MeshTable` in pinion roll angle.

Single-point tables are periodic in the mesh cycle Δφ = 2π/N_p: a periodic cubic spline.
Multi-point tables are stitched into one reference-pair engagement curve over ψ = φ − j Δφ,
interpolated by PCHIP (shape-preserving, no overshoot at the steep ends of an engagement) inside
the contact window and zero outside; pair j at φ is the reference curve at φ − j Δφ.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicSpline, PchipInterpolator

if TYPE_CHECKING:
    from solver.mesh_params import MeshState, MeshTable

FloatArray = npt.NDArray[np.float64]

#: Distance (in LTCA roll steps) within which a roll angle counts as on a contact-window edge.
EDGE_TOLERANCE = 1e-9
#: Quantities interpolated, with their trailing shapes.
_FIELDS: tuple[str, ...] = (
    "stiffness",
    "te_loaded",
    "te_unloaded",
    "h_pinion",
    "h_gear",
    "line_of_action",
    "mesh_point",
    "force",
)


def evaluate_table(table: MeshTable, phi: FloatArray, side: str = "right") -> MeshState:
    """Evaluate ``table`` at roll angles ``phi`` (shape (n_phi,), rad); see module docstring.

    ``side="left"`` gives left limits: at a contact-window edge the value just before the
    jump, and at a cycle end φ_0 + Δφ the slots as labelled in the cycle that ends there.
    """
    values, contact = _evaluate(table, phi, 0, _FIELDS, side)
    loa = values["line_of_action"]
    norm = np.linalg.norm(loa, axis=-1, keepdims=True)
    values["line_of_action"] = np.divide(loa, norm, out=np.zeros_like(loa), where=norm > 0)
    from solver.mesh_params import MeshState

    return MeshState(roll_angles=phi, in_contact=contact, **values)


def _evaluate(
    table: MeshTable, phi: FloatArray, nu: int, fields: tuple[str, ...] = _FIELDS,
    side: str = "right",
) -> tuple[dict[str, FloatArray], npt.NDArray[np.bool_]]:
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', not {side!r}")
    if table.kind == "single":
        return _periodic(table, phi, nu, fields)
    return _stitched(table, phi, nu, fields, side)


def slopes(table: MeshTable, phi: FloatArray, side: str = "right"
           ) -> tuple[FloatArray, FloatArray]:
    """Roll-angle derivatives of stiffness and unloaded TE, each shape (n_phi, n_if).

    dk/dφ in N/m/rad and de_0/dφ in m/rad, from the same splines as :func:`evaluate_table`
    (zero outside a pair's contact window).
    """
    values, _ = _evaluate(table, phi, 1, ("stiffness", "te_unloaded"), side)
    return values["stiffness"], values["te_unloaded"]


def _periodic(
    table: MeshTable, phi: FloatArray, nu: int, fields: tuple[str, ...]
) -> tuple[dict[str, FloatArray], npt.NDArray[np.bool_]]:
    grid = np.append(table.roll_angles, table.roll_angles[0] + table.mesh_pitch)
    out = {}
    for name in fields:
        y = np.asarray(getattr(table, name))
        y = np.concatenate([y, y[:1]], axis=0)
        out[name] = CubicSpline(grid, y, axis=0, bc_type="periodic")(_wrap(table, phi), nu)
    return out, np.ones((phi.shape[0], 1), dtype=bool)


def _wrap(table: MeshTable, phi: FloatArray) -> FloatArray:
    phi0 = table.roll_angles[0]
    return np.asarray(phi0 + np.mod(phi - phi0, table.mesh_pitch), dtype=np.float64)


def _wrap_left(table: MeshTable, phi: FloatArray) -> FloatArray:
    """φ wrapped into (φ_0, φ_0 + Δφ]: a cycle's end belongs to that cycle."""
    end = table.roll_angles[0] + table.mesh_pitch
    return np.asarray(end - np.mod(end - phi, table.mesh_pitch), dtype=np.float64)


def reference_curve(
    table: MeshTable,
) -> tuple[FloatArray, dict[str, FloatArray], npt.NDArray[np.bool_]]:
    """The multi-point table stitched into one tooth pair's engagement.

    Returns
    -------
    psi : ndarray, shape (n_roll · n_if,), rad
        Reference-pair roll coordinate ψ = φ_k − j Δφ, ascending, uniform.
    values : dict of ndarray, each shape (n_roll · n_if, …)
        Every interpolated quantity along ψ.
    in_contact : ndarray of bool, shape (n_roll · n_if,)
    """
    psi = (table.roll_angles[:, None] - table.pairs[None, :] * table.mesh_pitch).ravel()
    order = np.argsort(psi, kind="stable")
    values = {
        name: np.asarray(getattr(table, name)).reshape(psi.shape[0], -1)[order] for name in _FIELDS
    }
    return psi[order], values, table.in_contact.ravel()[order]


def _stitched(
    table: MeshTable, phi: FloatArray, nu: int, fields: tuple[str, ...], side: str = "right"
) -> tuple[dict[str, FloatArray], npt.NDArray[np.bool_]]:
    psi, values, contact = reference_curve(table)
    n_phi, n_if = phi.shape[0], table.n_interfaces
    wrapped = _wrap(table, phi) if side == "right" else _wrap_left(table, phi)
    arg = wrapped[:, None] - table.pairs[None, :] * table.mesh_pitch
    idx = np.flatnonzero(contact)
    out: dict[str, FloatArray] = {}
    if idx.size == 0:
        for name in fields:
            out[name] = np.zeros((n_phi, n_if, *np.asarray(getattr(table, name)).shape[2:]))
        return out, np.zeros((n_phi, n_if), dtype=bool)
    step = table.mesh_pitch / table.roll_angles.shape[0]
    lo, hi = psi[idx[0]], psi[idx[-1]]
    # A roll angle within EDGE_TOLERANCE roll steps of an edge is on it; the right limit there
    # is the state after the edge, the left limit the state before (whatever the rounding).
    tol = EDGE_TOLERANCE * step
    if side == "right":
        inside = (arg >= lo - 0.5 * step - tol) & (arg < hi + 0.5 * step - tol)
    else:
        inside = (arg > lo - 0.5 * step + tol) & (arg <= hi + 0.5 * step + tol)
    clipped = np.clip(arg, lo, hi).ravel()
    for name in fields:
        y = values[name][idx]
        tail = np.asarray(getattr(table, name)).shape[2:]
        if idx.size == 1:
            v = np.repeat(y if nu == 0 else 0.0 * y, clipped.shape[0], axis=0)
        else:
            v = PchipInterpolator(psi[idx], y, axis=0)(clipped, nu)
            if nu:
                v[(clipped <= lo) | (clipped >= hi)] = 0.0
        v = v.reshape(n_phi, n_if, *tail)
        mask = inside.reshape(n_phi, n_if, *([1] * len(tail)))
        out[name] = np.where(mask, v, 0.0)
    return out, inside
