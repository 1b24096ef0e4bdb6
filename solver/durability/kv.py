"""Dynamic-factor maps from per-tooth force histories (docs/durability.md §7).

K_v,tooth(n, T) = max_t F_tooth(t) / max_t F_tooth^qs(t): the peak simulated (dynamic) force on
one tooth pair over its engagement over the peak of its quasi-static (LTCA) share, both at the
same torque. This is the simulation counterpart of the ISO 6336-1 / ISO 10300-1 K_v (maximum
tooth load with internal dynamic loads over the externally applied load); the stress path does
not apply it again (:mod:`solver.durability.stress`).

Contact loss is marked two ways:

* ``contact_loss`` (mesh): the NLTV point summary's regime is not ``"no_impact"`` or its
  ``separation_fraction`` is > 0 (the whole mesh separated at some sample, or back-side contact);
* ``tooth_contact_loss``: between its first and last loaded sample the tooth's force drops to
  zero where its quasi-static share is positive: the pair separated inside its engagement.
  Zero force at the ends of the window (late entry, early exit) is not counted: a multi-point
  mesh does that even at low speed, from the load-sharing shift of the support deflections
  (solver.nltv.outputs, ``interface_regime``).

Examples
--------
>>> import numpy as np
>>> f, qs = np.array([0.0, 900.0, 1100.0, 0.0]), np.array([0.0, 1000.0, 1000.0, 0.0])
>>> dynamic_factor(f, qs)
1.1
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.durability.cycles import check_history
from solver.errors import SolverInputError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Significant digits to which speeds and torques are matched onto the grid.
GRID_DIGITS = 10


def dynamic_factor(force: npt.ArrayLike, quasi_static_force: npt.ArrayLike) -> float:
    """max F / max F^qs of one tooth history (NaN if the quasi-static force is never > 0).

    Raises
    ------
    SolverInputError
        If the histories are empty or of different lengths.
    """
    f = check_history(force, "force")
    qs = check_history(quasi_static_force, "quasi_static_force")
    if f.shape != qs.shape:
        raise SolverInputError(
            f"quasi_static_force: shape {qs.shape} does not match force {f.shape}"
        )
    top = float(np.max(qs))
    return float(np.max(f)) / top if top > 0.0 else math.nan


def tooth_contact_loss(force: npt.ArrayLike, quasi_static_force: npt.ArrayLike) -> bool:
    """Whether the tooth separates after taking load and before its last loaded sample, at a
    sample where its quasi-static share is positive (or never takes load although it has a
    quasi-static share).

    A late entry or an early exit (zero force at the ends of the window while the quasi-static
    share is positive: the load-sharing shift of the support deflections, present even at low
    speed) is not contact loss.
    """
    f = np.asarray(force, dtype=np.float64)
    qs = np.asarray(quasi_static_force, dtype=np.float64)
    loaded = np.flatnonzero(f > 0.0)
    if loaded.size == 0:
        return bool(np.any(qs > 0.0))
    inside = slice(int(loaded[0]), int(loaded[-1]) + 1)
    return bool(np.any((qs[inside] > 0.0) & (f[inside] <= 0.0)))


def mesh_contact_loss(regime: str, separation_fraction: float) -> bool:
    """Whether an NLTV point summary reports contact loss of the mesh (module docstring)."""
    return regime != "no_impact" or separation_fraction > 0.0


@dataclass(frozen=True)
class KvPoint:
    """The dynamic factor of one simulated operating point.

    Attributes
    ----------
    pinion_speed_rpm : float, rpm
    pinion_torque : float, N·m
    dynamic_factor : float
        K_v,tooth (NaN if undefined).
    contact_loss : bool
        Mesh contact loss from the point summary.
    tooth_contact_loss : bool
        The tooth separated inside its contact window.
    label : str
        Provenance (which result).
    """

    pinion_speed_rpm: float
    pinion_torque: float
    dynamic_factor: float
    contact_loss: bool = False
    tooth_contact_loss: bool = False
    label: str = ""


@dataclass(frozen=True, eq=False)
class DynamicFactorMap:
    """K_v over a pinion speed × torque grid, n_t torques and n_s speeds.

    Attributes
    ----------
    pinion_speed_rpm : ndarray, shape (n_s,), rpm
        Ascending.
    pinion_torque : ndarray, shape (n_t,), N·m
        Ascending.
    dynamic_factor : ndarray, shape (n_t, n_s)
        K_v,tooth; NaN where no point was simulated. Where several points fall on one cell
        (up and down sweeps), the largest.
    simulated : ndarray of bool, shape (n_t, n_s)
        A point was simulated at the cell.
    contact_loss : ndarray of bool, shape (n_t, n_s)
        Mesh contact loss at any point of the cell.
    tooth_contact_loss : ndarray of bool, shape (n_t, n_s)
        Tooth separation inside the contact window at any point of the cell.
    """

    pinion_speed_rpm: FloatArray
    pinion_torque: FloatArray
    dynamic_factor: FloatArray
    simulated: BoolArray
    contact_loss: BoolArray
    tooth_contact_loss: BoolArray

    def __post_init__(self) -> None:
        shape = (self.pinion_torque.shape[0], self.pinion_speed_rpm.shape[0])
        for name in ("dynamic_factor", "simulated", "contact_loss", "tooth_contact_loss"):
            arr = np.array(getattr(self, name), copy=True)
            if arr.shape != shape:
                raise SolverInputError(f"{name}: shape {arr.shape}, expected {shape}")
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        for name in ("pinion_speed_rpm", "pinion_torque"):
            arr = np.array(getattr(self, name), dtype=np.float64, copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def is_map(self) -> bool:
        """Whether the grid spans several speeds and several torques."""
        return bool(self.pinion_speed_rpm.size > 1 and self.pinion_torque.size > 1)


def _grid(values: Sequence[float]) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Distinct values, ascending (values equal to ``GRID_DIGITS`` significant digits count as
    one, represented by the first of them), and the index of each value into them."""
    keys = np.array([float(f"{v:.{GRID_DIGITS}g}") for v in values], dtype=np.float64)
    _, first, index = np.unique(keys, return_index=True, return_inverse=True)
    axis = np.asarray(values, dtype=np.float64)[first]
    return axis, np.asarray(index, dtype=np.int64).reshape(-1)


def dynamic_factor_map(points: Sequence[KvPoint]) -> DynamicFactorMap:
    """Arrange simulated points on their speed × torque grid.

    Raises
    ------
    SolverInputError
        If there are no points or a speed or torque is not finite.
    """
    if not points:
        raise SolverInputError("points: need at least one simulated point")
    for k, p in enumerate(points):
        if not (math.isfinite(p.pinion_speed_rpm) and math.isfinite(p.pinion_torque)):
            raise SolverInputError(f"points[{k}]: speed and torque must be finite")
    speeds, i_s = _grid([p.pinion_speed_rpm for p in points])
    torques, i_t = _grid([p.pinion_torque for p in points])
    shape = (torques.size, speeds.size)
    kv = np.full(shape, np.nan)
    simulated = np.zeros(shape, dtype=bool)
    loss = np.zeros(shape, dtype=bool)
    tooth_loss = np.zeros(shape, dtype=bool)
    for p, t, s in zip(points, i_t, i_s, strict=True):
        if not math.isnan(p.dynamic_factor):
            kv[t, s] = np.fmax(kv[t, s], p.dynamic_factor)
        simulated[t, s] = True
        loss[t, s] |= p.contact_loss
        tooth_loss[t, s] |= p.tooth_contact_loss
    return DynamicFactorMap(speeds, torques, kv, simulated, loss, tooth_loss)
