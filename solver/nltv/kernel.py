"""Compiled time integration of the 14-DOF NLTV equations (docs/formulation.md §3.4).

Fixed-step classical RK4 with a step that divides the mesh cycle, so every frequency point
reads the mesh tables at the same roll angles: row 2i is the start of step i, row 2i + 1 its
midpoint (tables hold 2 n_steps rows per cycle), and row i of the ``*_end`` tables its end, as
a left limit (a stiffness jump at a step boundary is seen before the jump by the last stage of
the step that ends there and after it by the next step). The right-hand side is

    M q̈ = Q_ext − K q − (C + Ω_p G₁) q̇ − Σ_j F_j h̃_j(φ)
    F_j = F(x_j, ẋ_j; k_j(φ), c_j(φ)),   x_j = h̃_jᵀq − e_j(φ),   ẋ_j = h̃_jᵀq̇ − Ω_p e_j'(φ)

with the contact law F of :mod:`solver.nltv.contact` (shifted backlash, force clipped at zero
in contact, damping gated to contact): F_j = k_j f(x_j) + c_j ẋ_j 𝟙[contact], f(x) = x
(x > 0, drive contact), 0 (−B ≤ x ≤ 0, separation), x + B (x < −B, back-side contact).
State y = [q (14), q̇ (14)].

Everything fixed for one mesh frequency reaches the kernels as one :class:`KernelInputs`.
All functions are ``nogil``: sweeps run points on threads in parallel.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from numba import njit

from solver.nltv.contact import contact_force

FloatArray = npt.NDArray[np.float64]

N_DOF = 14
N_STATE = 28


class KernelInputs(NamedTuple):
    """Everything the kernels read that is fixed for one mesh frequency.

    A plain named tuple: numba passes it in nopython mode as a heterogeneous tuple (the
    compiled signature holds each field's type, so array fields must keep their dtype,
    dimension, layout and writeability from call to call to reuse the compiled code). Build it
    with :func:`solver.nltv.steady.kernel_inputs`. n_if interfaces; the mesh tables hold
    2 ``n_steps`` rows per cycle (row 2i: start of step i, row 2i + 1: its midpoint), the
    ``*_end`` tables ``n_steps`` rows (row i: left limit at the end of step i).

    Attributes
    ----------
    n_steps : int — RK4 steps per mesh cycle
    dt : float, s — time step, 1 / (f_m n_steps)
    omega : float, rad/s — pinion speed Ω_p
    minv : shape (14,) — diagonal of M⁻¹, 1/kg (translations), 1/(kg·m²) (rotations)
    k_mat : shape (14, 14) — structural stiffness K, SI per DOF pair (N/m, N/rad, N·m/rad);
        the mesh stiffness is in the tables
    d_mat : shape (14, 14) — C + Ω_p G₁, structural damping plus gyroscopics, SI (N·s/m, …)
    q_ext : shape (14,), N or N·m — external load Q_ext
    kt : shape (2 n_steps, n_if), N/m — mesh stiffness k_j(φ), 0 outside the contact window
    ct : shape (2 n_steps, n_if), N·s/m — mesh damping c_j(φ)
    et : shape (2 n_steps, n_if), m — TE e_j(φ)
    det : shape (2 n_steps, n_if), m/rad — TE slope de_j/dφ
    ht : shape (2 n_steps, n_if, 14) — directional vectors h̃_j(φ), 1 (translations) and m
        (rotations)
    kt_end, ct_end, et_end, det_end, ht_end : shape (n_steps, n_if[, 14]) — the same five
        quantities at each step end, as left limits (:class:`solver.nltv.tables.StepEnds`)
    backlash : float, m — total backlash B along each line of action
    gate : bool — mesh damping only in contact (``NltvOptions.gate_damping``)
    """

    n_steps: int
    dt: float
    omega: float
    minv: FloatArray
    k_mat: FloatArray
    d_mat: FloatArray
    q_ext: FloatArray
    kt: FloatArray
    ct: FloatArray
    et: FloatArray
    det: FloatArray
    ht: FloatArray
    kt_end: FloatArray
    ct_end: FloatArray
    et_end: FloatArray
    det_end: FloatArray
    ht_end: FloatArray
    backlash: float
    gate: bool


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
        f = contact_force(x, xd, k, ct[row, s], backlash, gate)
        force[s] = f
        for j in range(N_DOF):
            dy[N_DOF + j] -= f * ht[row, s, j]
    for i in range(N_DOF):
        dy[N_DOF + i] *= minv[i]


@njit(cache=True, nogil=True)
def integrate_cycles(y0, n_cycles, p, record_from, rec_state,
                     rec_force):  # pragma: no cover - compiled
    """Integrate ``n_cycles`` mesh cycles from ``y0`` (shape (28,)) at the cycle start, with
    the per-frequency inputs ``p`` (:class:`KernelInputs`).

    Returns the Poincaré samples, shape (n_cycles + 1, 28): the state at each cycle start
    (row 0 is ``y0``). From cycle ``record_from`` on, the state and the interface forces at each
    step start go to ``rec_state`` (shape (n_rec, 28)) and ``rec_force`` (shape (n_rec, n_if)),
    n_rec = (n_cycles − record_from) · n_steps; pass empty arrays to record nothing.
    """
    n_steps, dt, omega, backlash, gate = p.n_steps, p.dt, p.omega, p.backlash, p.gate
    minv, k_mat, d_mat, q_ext = p.minv, p.k_mat, p.d_mat, p.q_ext
    kt, ct, et, det, ht = p.kt, p.ct, p.et, p.det, p.ht
    kt_end, ct_end, et_end, det_end, ht_end = p.kt_end, p.ct_end, p.et_end, p.det_end, p.ht_end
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
def poincare_map_batch(y0s, n_cycles, p):  # pragma: no cover - compiled
    """The state after ``n_cycles`` cycles from each row of ``y0s`` (shape (n, 28)), with the
    per-frequency inputs ``p`` (:class:`KernelInputs`)."""
    out = np.empty_like(y0s)
    no_state = np.empty((0, N_STATE))
    no_force = np.empty((0, p.kt.shape[1]))
    for r in range(y0s.shape[0]):
        q = integrate_cycles(y0s[r], n_cycles, p, n_cycles, no_state, no_force)
        out[r] = q[n_cycles]
    return out
# fmt: on
