"""The mesh contact law of the NLTV model: the one definition of F_j(x_j, ẋ_j).

For an interface with stiffness k ≥ 0 (N/m), damping c ≥ 0 (N·s/m) and total backlash B > 0
(m), at deflection x = h̃ᵀq − e(φ) (m) and deflection rate ẋ = h̃ᵀq̇ − Ω_p e'(φ) (m/s):

    x > 0        drive-side contact   F = max(k x + c ẋ, 0)
    −B ≤ x ≤ 0   gap (separation)     F = 0, or c ẋ when the damping is not gated
    x < −B       back-side contact    F = min(k (x + B) + c ẋ, 0)

that is F = k f(x) + c ẋ 𝟙[contact] with the shifted backlash function f(x) = x, 0, x + B, and
in contact the force is clipped at zero (drive F ≥ 0, back F ≤ 0): the damper cannot make a
flank pull just before it separates. ``gate`` (``NltvOptions.gate_damping``) keeps the mesh
damper only in contact; without it the damper also acts across the gap. F is the force along
the line of action, positive pushing the flanks apart on the drive side. Whether the interface
is inside its contact window at all (k > 0) is the caller's business: outside it F is 0.

Two implementations of the same arithmetic, operation for operation, so they agree bit for bit
(``tests/solver/test_nltv_contact.py`` checks it on every branch):

* :func:`contact_force`: scalar, compiled with numba and inlined into the integration kernel
  (:func:`solver.nltv.kernel._rhs`);
* :func:`contact_force_array`: its numpy twin, element-wise with broadcasting, for the outputs
  (:mod:`solver.nltv.outputs`), the benchmarks and the tests.

:func:`contact_state_array` classifies deflections by the same thresholds (the codes
``DRIVE_CONTACT``, ``NO_CONTACT``, ``BACK_CONTACT``).

Numba's on-disk cache checks only the source file of the cached function itself: after an
edit of this module, touch ``solver/nltv/kernel.py`` (or delete its ``kernel.*.nbi`` and
``.nbc`` files in ``__pycache__``), or the kernel loads the law it was compiled with.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]

#: Contact-state code: drive-side contact, x > 0.
DRIVE_CONTACT = 1
#: Contact-state code: in the backlash gap, −B ≤ x ≤ 0 (also used outside the contact window).
NO_CONTACT = 0
#: Contact-state code: back-side (coast) contact, x < −B.
BACK_CONTACT = -1


# fmt: off
@njit(inline="always", nogil=True, cache=True, fastmath=False)
def contact_force(x: float, xd: float, k: float, c: float, backlash: float,
                  gate: bool) -> float:  # pragma: no cover - compiled
    """Force of one interface, N (see the module docstring).

    Parameters
    ----------
    x : float, m — deflection x = h̃ᵀq − e(φ)
    xd : float, m/s — deflection rate ẋ
    k : float, N/m — mesh stiffness k(φ)
    c : float, N·s/m — mesh damping c(φ)
    backlash : float, m — total backlash B along the line of action
    gate : bool — mesh damping only in contact (no force across the gap)
    """
    if x > 0.0:
        return max(k * x + c * xd, 0.0)                 # a flank pushes, never pulls
    if x < -backlash:
        return min(k * (x + backlash) + c * xd, 0.0)
    if gate:
        return 0.0
    return c * xd
# fmt: on


def contact_force_array(
    x: npt.ArrayLike,
    xd: npt.ArrayLike,
    k: npt.ArrayLike,
    c: npt.ArrayLike,
    backlash: float,
    gate: bool,
) -> FloatArray:
    """:func:`contact_force` element-wise, numpy; the arguments broadcast against each other.

    Parameters
    ----------
    x : array_like, m — deflections
    xd : array_like, m/s — deflection rates
    k : array_like, N/m — mesh stiffnesses
    c : array_like, N·s/m — mesh dampings
    backlash : float, m
    gate : bool

    Returns
    -------
    ndarray, N
        The forces, of the broadcast shape of the four arrays.
    """
    xa = np.asarray(x, dtype=np.float64)
    ka = np.asarray(k, dtype=np.float64)
    cxd = np.asarray(c, dtype=np.float64) * np.asarray(xd, dtype=np.float64)
    push = ka * xa + cxd
    pull = ka * (xa + backlash) + cxd
    # max(push, 0.0) and min(pull, 0.0) with the scalar law's (Python's) semantics: the value
    # itself unless 0.0 is strictly beyond it, so −0.0 and NaN pass through (np.maximum and
    # np.minimum may turn −0.0 into +0.0)
    force = np.where(xa > 0.0, np.where(push < 0.0, 0.0, push),
                     np.where(xa < -backlash, np.where(pull > 0.0, 0.0, pull),
                              0.0 if gate else cxd))
    return np.asarray(force, dtype=np.float64)


def contact_state_array(x: npt.ArrayLike, backlash: float) -> npt.NDArray[np.int8]:
    """Contact state of each deflection x (m): ``DRIVE_CONTACT`` (x > 0), ``BACK_CONTACT``
    (x < −B) or ``NO_CONTACT`` (the gap, −B ≤ x ≤ 0, and NaN); int8, the shape of ``x``."""
    xa = np.asarray(x, dtype=np.float64)
    state = np.full(xa.shape, NO_CONTACT, dtype=np.int8)
    state[xa > 0.0] = DRIVE_CONTACT
    state[xa < -backlash] = BACK_CONTACT
    return state
