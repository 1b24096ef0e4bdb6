"""Frames, directional vectors and rotation radii (docs/formulation.md §1, §3.2).

A body frame S_l has origin O_l (shape (3,), m) and axes A_l (shape (3, 3), columns X_l, Y_l,
Z_l in the global frame). A vector v in the global frame is A_lᵀ v in S_l; a point r is
A_lᵀ (r − O_l).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def directional_vector(
    point: npt.ArrayLike, line_of_action: npt.ArrayLike, origin: npt.ArrayLike, axes: npt.ArrayLike
) -> FloatArray:
    """Directional vector h_l = [n_l; R_l × n_l] of a mesh interface in body frame l.

    Parameters
    ----------
    point : array_like, shape (..., 3), m
        Mesh point R in the global frame.
    line_of_action : array_like, shape (..., 3)
        Unit line of action L (force on the gear) in the global frame.
    origin : array_like, shape (3,), m
        Body-frame origin O_l.
    axes : array_like, shape (3, 3)
        A_l, columns X_l, Y_l, Z_l.

    Returns
    -------
    ndarray, shape (..., 6)
        [n_x, n_y, n_z, λ_x, λ_y, λ_z]: components of L in S_l (dimensionless) and the
        directional rotation radii λ (m). The approach of body l's material point at R along L
        is h_lᵀ q_l.

    Examples
    --------
    >>> import numpy as np
    >>> h = directional_vector([0.1, 0, 0], [0, 1, 0], np.zeros(3), np.eye(3))
    >>> h.round(12).tolist()
    [0.0, 1.0, 0.0, 0.0, 0.0, 0.1]
    """
    a = np.asarray(axes, dtype=np.float64)
    r_local = (np.asarray(point, dtype=np.float64) - np.asarray(origin, dtype=np.float64)) @ a
    n_local = np.asarray(line_of_action, dtype=np.float64) @ a
    lam = np.cross(r_local, n_local)
    return np.concatenate([n_local, lam], axis=-1)


def rotation_radius_z(
    point: npt.ArrayLike, normal: npt.ArrayLike, origin: npt.ArrayLike, spin_axis: npt.ArrayLike
) -> FloatArray:
    """λ_z = n · (Z × (r − O)), shape (...,), m: lever arm of a force along n about Z."""
    r = np.asarray(point, dtype=np.float64) - np.asarray(origin, dtype=np.float64)
    w = np.cross(np.asarray(spin_axis, dtype=np.float64), r)
    return np.asarray(np.sum(np.asarray(normal, dtype=np.float64) * w, axis=-1), dtype=np.float64)
