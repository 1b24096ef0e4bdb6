"""Compiled time integration of the 14-DOF NLTV equations (physics.md §3.4).

Fixed-step classical RK4 with a step that divides the mesh cycle, so every frequency point
reads the mesh tables at the same roll angles: row 2i is the start of step i, row 2i + 1 its
midpoint (tables hold 2 n_steps rows per cycle), and row i of the ``*_end`` tables its end, as
a left limit (a stiffness jump at a step boundary is seen before the jump by the last stage of
the step that ends there and after it by the next step). The right-hand side is

    M q̈ = Q_ext − K q − (C + Ω_p G₁) q̇ − Σ_j F_j h̃_j(φ)
    F_j = k_j(φ) f(x_j) + c_j(φ) ẋ_j 𝟙[contact],   x_j = h̃_jᵀq − e_j(φ),   ẋ_j = h̃_jᵀq̇ − Ω_p e_j'(φ)

with the shifted backlash function f(x) = x (x > 0, drive contact), 0 (−B ≤ x ≤ 0, separation),
x + B (x < −B, back-side contact). In contact the force is clipped at zero (drive ≥ 0, back ≤ 0):
the damper cannot make a flank pull just before it separates. State y = [q (14), q̇ (14)].

All functions are ``nogil``: sweeps run points on threads in parallel.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]

N_DOF = 14
N_STATE = 28


# fmt: off
@njit(cache=True, nogil=True, fastmath=False)
def _rhs(y, row, omega, minv, k_mat, d_mat, q_ext, kt, ct, et, det, ht, backlash, gate,
         dy, force):  # pragma: no cover - compiled
    n_if = kt.shape[1]
    for i in range(N_DOF):
        acc = q_ext[i]
        for j in range(N_DOF):
            acc -= k_mat[i, j] * y[j] + d_mat[i, j] * y[N_DOF + j]
        dy[N_DOF + i] = acc
        dy[i] = y[N_DOF + i]
    for s in range(n_if):
        k = kt[row, s]
        force[s] = 0.0
        if k == 0.0:
            continue
        x = -et[row, s]
        xd = -omega * det[row, s]
        for j in range(N_DOF):
            x += ht[row, s, j] * y[j]
            xd += ht[row, s, j] * y[N_DOF + j]
        if x > 0.0:
            f = max(k * x + ct[row, s] * xd, 0.0)      # a flank pushes, never pulls
        elif x < -backlash:
            f = min(k * (x + backlash) + ct[row, s] * xd, 0.0)
        else:
            f = 0.0
            if not gate:
                f = ct[row, s] * xd
        force[s] = f
        for j in range(N_DOF):
            dy[N_DOF + j] -= f * ht[row, s, j]
    for i in range(N_DOF):
        dy[N_DOF + i] *= minv[i]


@njit(cache=True, nogil=True)
def integrate_cycles(y0, n_cycles, n_steps, dt, omega, minv, k_mat, d_mat, q_ext,
                     kt, ct, et, det, ht, kt_end, ct_end, et_end, det_end, ht_end,
                     backlash, gate, record_from, rec_state,
                     rec_force):  # pragma: no cover - compiled
    """Integrate ``n_cycles`` mesh cycles from ``y0`` (shape (28,)) at the cycle start.

    Returns the Poincaré samples, shape (n_cycles + 1, 28): the state at each cycle start
    (row 0 is ``y0``). From cycle ``record_from`` on, the state and the interface forces at each
    step start go to ``rec_state`` (shape (n_rec, 28)) and ``rec_force`` (shape (n_rec, n_if)),
    n_rec = (n_cycles − record_from) · n_steps; pass empty arrays to record nothing.
    """
    n_if = kt.shape[1]
    y = y0.copy()
    tmp = np.empty(N_STATE)
    ks = np.empty((4, N_STATE))
    force = np.empty(n_if)
    scratch = np.empty(n_if)
    poincare = np.empty((n_cycles + 1, N_STATE))
    poincare[0] = y
    # classical RK4: stage s starts from y + a[s] dt k[s-1]; weights b
    a = (0.0, 0.5, 0.5, 1.0)
    b = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)
    rec = 0
    for c in range(n_cycles):
        for i in range(n_steps):
            for stage in range(4):
                if stage == 0:
                    tmp[:] = y
                else:
                    for m in range(N_STATE):
                        tmp[m] = y[m] + a[stage] * dt * ks[stage - 1, m]
                if stage < 3:           # step start (row 2i), then twice the midpoint
                    row = 2 * i if stage == 0 else 2 * i + 1
                    _rhs(tmp, row, omega, minv, k_mat, d_mat, q_ext, kt, ct, et, det, ht,
                         backlash, gate, ks[stage], force if stage == 0 else scratch)
                else:                   # step end: left limits
                    _rhs(tmp, i, omega, minv, k_mat, d_mat, q_ext, kt_end, ct_end, et_end,
                         det_end, ht_end, backlash, gate, ks[stage], scratch)
            if c >= record_from and rec < rec_state.shape[0]:
                rec_state[rec] = y
                rec_force[rec] = force
                rec += 1
            for m in range(N_STATE):
                y[m] += dt * (b[0] * ks[0, m] + b[1] * ks[1, m] + b[2] * ks[2, m]
                              + b[3] * ks[3, m])
        poincare[c + 1] = y
    return poincare


@njit(cache=True, nogil=True)
def poincare_map_batch(y0s, n_cycles, n_steps, dt, omega, minv, k_mat, d_mat, q_ext,
                       kt, ct, et, det, ht, kt_end, ct_end, et_end, det_end, ht_end,
                       backlash, gate):  # pragma: no cover - compiled
    """The state after ``n_cycles`` cycles from each row of ``y0s`` (shape (n, 28))."""
    out = np.empty_like(y0s)
    no_state = np.empty((0, N_STATE))
    no_force = np.empty((0, kt.shape[1]))
    for r in range(y0s.shape[0]):
        p = integrate_cycles(y0s[r], n_cycles, n_steps, dt, omega, minv, k_mat, d_mat, q_ext,
                             kt, ct, et, det, ht, kt_end, ct_end, et_end, det_end, ht_end,
                             backlash, gate, n_cycles, no_state, no_force)
        out[r] = p[n_cycles]
    return out
# fmt: on
