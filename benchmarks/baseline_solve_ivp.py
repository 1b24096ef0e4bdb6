"""The NLTV steady state written the obvious way: ``scipy.integrate.solve_ivp`` on a numpy RHS.

This is the reference against which ``benchmarks/nltv_sweep.py`` measures the compiled
fixed-step RK4 + shooting solver of :mod:`solver.nltv`. It integrates the same equations as
:func:`solver.nltv.kernel._rhs` (docs/formulation.md §3.4),

    M q̈ = Q_ext − K q − (C + Ω_p G₁) q̇ − Σ_j F_j h̃_j(φ)
    F_j = k_j(φ) f(x_j) + c_j(φ) ẋ_j 𝟙[contact],   x_j = h̃_jᵀq − e_j(φ),
    ẋ_j = h̃_jᵀq̇ − Ω_p e_j'(φ),   φ = φ_0 + Ω_p t,

with the shifted backlash f(x) = x (x > 0), 0 (−B ≤ x ≤ 0), x + B (x < −B) and the contact
force clipped at zero (drive F ≥ 0, back F ≤ 0: a flank pushes, never pulls) — the kernel's
contact law, through its numpy twin :func:`solver.nltv.contact.contact_force_array` — from the
same matrices, loads and static state of the :class:`~solver.nltv.system.NltvSystem`, with an
adaptive Runge–Kutta method at ``rtol = 1e-8``: RK45 by default. DOP853's dense output (the
``t_eval`` samples) was off by up to 34 µm at some cycle boundaries at 100 Hz, although its
integrated solution was right; RK45 had no such error and needed fewer RHS calls.

Mesh parameters. Calling ``MeshTable.evaluate`` inside the RHS is not an option (≈ 4 ms per
call: it rebuilds the PCHIP splines; a point needs 10⁵–10⁶ calls), so the RHS interpolates
*linearly* in roll angle on a dense uniform table tabulated once from the same splines
(``system.tables(n)``, i.e. ``MeshTable.evaluate`` and ``solver.interpolation.slopes``), by
default about 8192 rows per mesh cycle (rounded to put the contact-window edges on rows). The
interpolation error is O((Δφ/8192)²) inside a contact window; the stiffness step at a window
edge is smeared over one row (Δφ/8192).

Steady state by brute force, cycle by cycle, with the solver's Poincaré test: the state at
the cycle starts y_k = y(t_0 + kT) (T = 1/f_m) must satisfy ‖y_{k+1} − y_k‖_E < tol ·
‖y_static‖_E for ``converged_cycles`` consecutive cycles (period 1 only), capped at
``max_cycles`` (and optionally a wall-clock budget). Then ``record_cycles`` cycles are recorded
at the fixed-step solver's sample instants (``steps_per_cycle`` per cycle) and the RMS of the
translational DTE fluctuation δ(t) = h_refᵀ q(t) is taken over them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp

from solver.nltv.contact import contact_force_array
from solver.nltv.system import NltvSystem

FloatArray = npt.NDArray[np.float64]

#: Dense-table resolution: ``system.tables(n)`` holds 2 n rows per cycle; n is this rounded
#: up to a multiple of ``system.step_multiple`` so the contact-window edges fall on rows.
DEFAULT_GRID_STEPS = 4096
#: Cycles per ``solve_ivp`` call while waiting for the Poincaré test.
CHUNK_CYCLES = 16


@dataclass(frozen=True)
class BaselineResult:
    """Outcome of one baseline point.

    Attributes
    ----------
    mesh_frequency_hz : float, Hz
    status : {"periodic", "max_cycles", "time_budget", "failed"}
        ``"periodic"``: the Poincaré test passed; otherwise the transient was cut short (the
        recorded cycles are then not a converged steady state).
    transient_cycles : int
        Cycles integrated before the recording.
    recorded_cycles : int
    residual : float
        Last Poincaré distance before the recording, relative to the static state.
    nfev : int
        Right-hand-side evaluations, transient and recording together.
    wall_s : float, s
        Wall time of the whole point.
    rms_dte : float, m
        RMS of the translational DTE fluctuation over the recorded cycles.
    dte : shape (n_rec,), m
        The recorded translational DTE h_refᵀ q(t).
    final_state : shape (28,)
        The state after the recording.
    """

    mesh_frequency_hz: float
    status: str
    transient_cycles: int
    recorded_cycles: int
    residual: float
    nfev: int
    wall_s: float
    rms_dte: float
    dte: FloatArray
    final_state: FloatArray


def state_scales(system: NltvSystem) -> FloatArray:
    """Per-component state scale, shape (28,): the displacement (velocity) that stores the
    static state's energy ‖y_s‖_E² in that coordinate alone, ‖y_s‖_E / √K̄_ii (/ √M_ii).

    ``atol = rtol · scale`` is then the tolerance of the Poincaré test, per component.
    """
    ref = float(system.energy_norm(system.static_state)) or 1.0
    diag = np.concatenate([np.diag(system.energy_matrix), 1.0 / system.minv])
    return np.asarray(ref / np.sqrt(np.maximum(diag, 1e-300)), dtype=np.float64)


def dense_grid_steps(system: NltvSystem, grid_steps: int = DEFAULT_GRID_STEPS) -> int:
    """``grid_steps`` rounded up to a multiple of the system's step multiple (if it has one)."""
    m = int(getattr(system, "step_multiple", 1) or 1)
    return m * -(-grid_steps // m)


def make_rhs(
    system: NltvSystem,
    mesh_frequency_hz: float,
    grid_steps: int = DEFAULT_GRID_STEPS,
    gate_damping: bool = True,
) -> Callable[[float, FloatArray], FloatArray]:
    """The right-hand side y' = g(t, y) at mesh frequency ``mesh_frequency_hz`` (plain numpy).

    t = 0 is roll angle φ_0 (the first row of the mesh tables), as in the compiled kernel.
    The dense table has 2 ``dense_grid_steps(system, grid_steps)`` rows per cycle.
    """
    tb = system.tables(dense_grid_steps(system, grid_steps))
    n_rows = tb.n_grid
    omega = system.pinion_speed(mesh_frequency_hz)

    # one table per quantity, with the first row appended so that row i + 1 always exists
    def wrap(a: FloatArray) -> FloatArray:
        return np.concatenate([a, a[:1]], axis=0)

    k_tab, c_tab, e_tab, de_tab, h_tab = (
        wrap(tb.stiffness),
        wrap(tb.damping),
        wrap(tb.te),
        wrap(tb.te_slope),
        wrap(tb.h),
    )
    k_mat = system.stiffness
    d_mat = system.damping + omega * system.gyroscopic_unit
    q_ext, minv, backlash = system.load, system.minv, system.backlash
    rows_per_second = mesh_frequency_hz * n_rows  # φ − φ_0 = Ω_p t ⇒ row = f_m t n_rows

    def rhs(t: float, y: FloatArray) -> FloatArray:
        u = (t * rows_per_second) % n_rows
        i = int(u)
        w = u - i
        k = (1.0 - w) * k_tab[i] + w * k_tab[i + 1]
        c = (1.0 - w) * c_tab[i] + w * c_tab[i + 1]
        e = (1.0 - w) * e_tab[i] + w * e_tab[i + 1]
        de = (1.0 - w) * de_tab[i] + w * de_tab[i + 1]
        h = (1.0 - w) * h_tab[i] + w * h_tab[i + 1]
        q, v = y[:14], y[14:]
        x = h @ q - e
        xd = h @ v - omega * de
        # the kernel's contact law: in contact a flank pushes, never pulls
        force = contact_force_array(x, xd, k, c, backlash, gate_damping)
        acc = minv * (q_ext - k_mat @ q - d_mat @ v - h.T @ force)
        return np.concatenate([v, acc])

    return rhs


def solve_point_ivp(
    system: NltvSystem,
    mesh_frequency_hz: float,
    *,
    steps_per_cycle: int,
    y0: FloatArray | None = None,
    method: str = "RK45",
    rtol: float = 1e-8,
    tolerance: float = 1e-6,
    converged_cycles: int = 5,
    max_cycles: int = 3000,
    time_budget_s: float | None = None,
    record_cycles: int = 32,
    grid_steps: int = DEFAULT_GRID_STEPS,
    transient: bool = True,
) -> BaselineResult:
    """Brute-force steady state and recording at one mesh frequency with ``solve_ivp``.

    Parameters
    ----------
    system : NltvSystem
    mesh_frequency_hz : float, Hz
    steps_per_cycle : int
        Samples per recorded cycle (use the fixed-step solver's, so both RMS values are taken
        on the same instants).
    y0 : shape (28,), optional
        Start state at a cycle start; default the static state.
    method : {"RK45", "DOP853"}
    rtol : float
        ``atol = rtol · state_scales(system)``.
    tolerance, converged_cycles : float, int
        The Poincaré test (energy norm relative to the static state).
    max_cycles : int
        Cap on transient cycles.
    time_budget_s : float, optional
        Cap on the transient's wall time; checked after every chunk of 16 cycles.
    record_cycles : int
    grid_steps : int
        Dense-table resolution (2 ``grid_steps`` rows per cycle).
    transient : bool
        ``False``: record straight from ``y0`` (e.g. an already periodic state).
    """
    start = time.perf_counter()
    f = float(mesh_frequency_hz)
    period = 1.0 / f
    rhs = make_rhs(system, f, grid_steps)
    atol = rtol * state_scales(system)
    ref = float(system.energy_norm(system.static_state)) or 1.0
    y = np.array(system.static_state if y0 is None else y0, dtype=np.float64)
    t, cycles, nfev = 0.0, 0, 0
    status, residual = "periodic", float("nan")
    if transient:
        passed = 0
        status = "max_cycles"
        while cycles < max_cycles:
            n = min(CHUNK_CYCLES, max_cycles - cycles)
            t_eval = t + period * np.arange(1, n + 1)
            sol = solve_ivp(
                rhs, (t, t_eval[-1]), y, method=method, rtol=rtol, atol=atol, t_eval=t_eval
            )
            nfev += int(sol.nfev)
            if not sol.success:
                status = "failed"
                break
            samples = np.vstack([y, sol.y.T])
            dist = system.energy_norm(np.diff(samples, axis=0)) / ref
            converged_at = -1
            for k, dk in enumerate(dist):
                passed = passed + 1 if dk < tolerance else 0
                if passed >= converged_cycles:
                    converged_at = k
                    break
            residual = float(dist[-1] if converged_at < 0 else dist[converged_at])
            if converged_at >= 0:
                # restart the recording at the cycle start where the test passed
                t, y, cycles = (
                    float(t_eval[converged_at]),
                    samples[converged_at + 1],
                    cycles + (converged_at + 1),
                )
                status = "periodic"
                break
            t, y, cycles = float(t_eval[-1]), samples[-1], cycles + n
            if time_budget_s is not None and time.perf_counter() - start > time_budget_s:
                status = "time_budget"
                break
    n_rec = record_cycles * steps_per_cycle
    t_rec = t + period * np.arange(n_rec + 1) / steps_per_cycle
    sol = solve_ivp(rhs, (t, t_rec[-1]), y, method=method, rtol=rtol, atol=atol, t_eval=t_rec)
    nfev += int(sol.nfev)
    if not sol.success or sol.y.shape[1] != n_rec + 1:
        status = "failed"
        dte = np.full(n_rec, np.nan)
        final = np.full(28, np.nan)
    else:
        dte = np.asarray(system.h_reference @ sol.y[:14, :n_rec], dtype=np.float64)
        final = np.asarray(sol.y[:, -1], dtype=np.float64)
    return BaselineResult(
        mesh_frequency_hz=f,
        status=status,
        transient_cycles=cycles,
        recorded_cycles=record_cycles,
        residual=residual,
        nfev=nfev,
        wall_s=time.perf_counter() - start,
        rms_dte=float(np.std(dte)),
        dte=dte,
        final_state=final,
    )
