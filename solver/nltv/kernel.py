"""Compiled time integration of the 14-DOF NLTV equations (physics.md §3.4).

Fixed-step classical RK4 with a step that divides the mesh cycle, so every frequency point
reads the mesh tables at the same roll angles: row 2i is the start of step i, row 2i + 1 its
midpoint (tables hold 2 n_steps rows per cycle). The right-hand side is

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


@njit(cache=True, nogil=True, fastmath=False)
def _rhs(
    y, row, omega, minv, k_mat, d_mat, q_ext, kt, ct, et, det, ht, backlash, gate, dy, force
):  # pragma: no cover - compiled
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
            f = max(k * x + ct[row, s] * xd, 0.0)  # a flank pushes, never pulls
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
def integrate_cycles(
    y0,
    n_cycles,
    n_steps,
    dt,
    omega,
    minv,
    k_mat,
    d_mat,
    q_ext,
    kt,
    ct,
    et,
    det,
    ht,
    backlash,
    gate,
    record_from,
    rec_state,
    rec_force,
):  # pragma: no cover - compiled
    """Integrate ``n_cycles`` mesh cycles from ``y0`` (shape (28,)) at the cycle start.

    Returns the Poincaré samples, shape (n_cycles + 1, 28): the state at each cycle start
    (row 0 is ``y0``). From cycle ``record_from`` on, the state and the interface forces at each
    step start go to ``rec_state`` (shape (n_rec, 28)) and ``rec_force`` (shape (n_rec, n_if)),
    n_rec = (n_cycles − record_from) · n_steps; pass empty arrays to record nothing.
    """
    n_if = kt.shape[1]
    y = y0.copy()
    tmp = np.empty(N_STATE)
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    force = np.empty(n_if)
    scratch = np.empty(n_if)
    poincare = np.empty((n_cycles + 1, N_STATE))
    poincare[0] = y
    half = 0.5 * dt
    sixth = dt / 6.0
    n_rows = 2 * n_steps
    rec = 0
    for c in range(n_cycles):
        for i in range(n_steps):
            row = 2 * i
            mid = row + 1
            end = (row + 2) % n_rows
            _rhs(
                y,
                row,
                omega,
                minv,
                k_mat,
                d_mat,
                q_ext,
                kt,
                ct,
                et,
                det,
                ht,
                backlash,
                gate,
                k1,
                force,
            )
            if c >= record_from and rec < rec_state.shape[0]:
                rec_state[rec] = y
                rec_force[rec] = force
                rec += 1
            for m in range(N_STATE):
                tmp[m] = y[m] + half * k1[m]
            _rhs(
                tmp,
                mid,
                omega,
                minv,
                k_mat,
                d_mat,
                q_ext,
                kt,
                ct,
                et,
                det,
                ht,
                backlash,
                gate,
                k2,
                scratch,
            )
            for m in range(N_STATE):
                tmp[m] = y[m] + half * k2[m]
            _rhs(
                tmp,
                mid,
                omega,
                minv,
                k_mat,
                d_mat,
                q_ext,
                kt,
                ct,
                et,
                det,
                ht,
                backlash,
                gate,
                k3,
                scratch,
            )
            for m in range(N_STATE):
                tmp[m] = y[m] + dt * k3[m]
            _rhs(
                tmp,
                end,
                omega,
                minv,
                k_mat,
                d_mat,
                q_ext,
                kt,
                ct,
                et,
                det,
                ht,
                backlash,
                gate,
                k4,
                scratch,
            )
            for m in range(N_STATE):
                y[m] += sixth * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
        poincare[c + 1] = y
    return poincare


@njit(cache=True, nogil=True)
def poincare_map_batch(
    y0s,
    n_cycles,
    n_steps,
    dt,
    omega,
    minv,
    k_mat,
    d_mat,
    q_ext,
    kt,
    ct,
    et,
    det,
    ht,
    backlash,
    gate,
):  # pragma: no cover - compiled
    """The state after ``n_cycles`` cycles from each row of ``y0s`` (shape (n, 28))."""
    out = np.empty_like(y0s)
    no_state = np.empty((0, N_STATE))
    no_force = np.empty((0, kt.shape[1]))
    for r in range(y0s.shape[0]):
        p = integrate_cycles(
            y0s[r],
            n_cycles,
            n_steps,
            dt,
            omega,
            minv,
            k_mat,
            d_mat,
            q_ext,
            kt,
            ct,
            et,
            det,
            ht,
            backlash,
            gate,
            n_cycles,
            no_state,
            no_force,
        )
        out[r] = p[n_cycles]
    return out
