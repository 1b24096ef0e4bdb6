"""Steady-state response of one operating point: shooting, Poincaré verification, recording.

1. Start from ``y0`` (default: the static equilibrium, so the driveline modes are not rung up).
2. Integrate a few warm-up cycles.
3. Shooting: chord-Newton iterations on the Poincaré map P(y) − y = 0 with a finite-difference
   monodromy matrix Φ = ∂P/∂y (28 perturbed one-cycle integrations). For a response without
   contact loss the map is affine and one step lands on the periodic orbit; the lightly damped
   driveline modes (decay times of hundreds of mesh cycles) need not be waited out. Φ also gives
   the Floquet multipliers (the orbit's stability).
4. Verification by plain integration: the state one period later must agree within
   ``tolerance`` (energy norm, relative to the static state) for ``converged_cycles`` cycles in a
   row, for the smallest period n ≤ ``max_period`` that does. An unstable orbit found by shooting
   fails here and the integration carries on to an attracting one. If nothing converges within
   ``max_cycles`` the status is ``"non_periodic"`` (the Poincaré distances stopped shrinking:
   quasi-periodic or chaotic) or ``"max_cycles"`` (still converging): reported, never averaged.
5. Record ``record_cycles`` (a multiple of the period) of the steady state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.nltv.kernel import N_STATE, KernelInputs, integrate_cycles, poincare_map_batch
from solver.nltv.system import NltvOptions, NltvSystem, StatusName

FloatArray = npt.NDArray[np.float64]

#: Relative finite-difference step of the monodromy matrix, in units of each state's scale.
FD_STEP = 1e-6
#: Largest shooting step, in units of (‖y − y_static‖_E + ‖y_static‖_E).
STEP_LIMIT = 3.0
#: Cycles integrated per compiled call while verifying or waiting for convergence.
CHUNK_CYCLES = 16


@dataclass(frozen=True, eq=False)
class SteadyState:
    """The steady-state cycles of one operating point, as integrated.

    Attributes
    ----------
    mesh_frequency_hz : float
    pinion_speed : float, rad/s
    steps_per_cycle : int
    dt : float, s
    status : {"periodic", "non_periodic", "max_cycles"}
    period : int
        Period in mesh cycles (0 when not periodic).
    cycles : int
        Mesh cycles integrated, counting each shooting trajectory.
    newton_iterations : int
    residual : float
        Last Poincaré distance, relative to the static state (energy norm).
    floquet_modulus : float
        Largest |μ| of the monodromy matrix without the two rigid-body multipliers (< 1:
        stable orbit); NaN when no shooting was done.
    time : shape (n_rec,), s — from the start of the recording
    roll_rows : shape (n_rec,), int — row of the mesh tables at each sample
    state : shape (n_rec, 28) — [q; q̇] at each step start
    force : shape (n_rec, n_if), N — interface forces F_j
    final_state : shape (28,) — state after the recording, at a cycle start
    message : str
    gate_damping : bool — the mesh damping acted only in contact (``NltvOptions``)
    """

    mesh_frequency_hz: float
    pinion_speed: float
    steps_per_cycle: int
    dt: float
    status: StatusName
    period: int
    cycles: int
    newton_iterations: int
    residual: float
    floquet_modulus: float
    time: FloatArray
    roll_rows: npt.NDArray[np.int64]
    state: FloatArray
    force: FloatArray
    final_state: FloatArray
    message: str
    gate_damping: bool = True

    @property
    def recorded_cycles(self) -> int:
        return int(self.state.shape[0] // self.steps_per_cycle)


def kernel_inputs(
    system: NltvSystem, mesh_frequency_hz: float, n_steps: int, gate_damping: bool = True
) -> KernelInputs:
    """The kernels' per-frequency inputs (:class:`~solver.nltv.kernel.KernelInputs`).

    Parameters
    ----------
    system : NltvSystem
    mesh_frequency_hz : float, Hz
    n_steps : int
        RK4 steps per mesh cycle (``system.steps_per_cycle(f, options)``).
    gate_damping : bool, default True
        Mesh damping only in contact (``NltvOptions.gate_damping``).
    """
    omega = system.pinion_speed(mesh_frequency_hz)
    tb = system.tables(n_steps)
    ends = tb.step_ends()
    return KernelInputs(
        n_steps=n_steps,
        dt=1.0 / (mesh_frequency_hz * n_steps),
        omega=omega,
        minv=system.minv,
        k_mat=system.stiffness,
        d_mat=system.damping + omega * system.gyroscopic_unit,
        q_ext=system.load,
        kt=tb.stiffness,
        ct=tb.damping,
        et=tb.te,
        det=tb.te_slope,
        ht=tb.h,
        kt_end=ends.stiffness,
        ct_end=ends.damping,
        et_end=ends.te,
        det_end=ends.te_slope,
        ht_end=ends.h,
        backlash=system.backlash,
        gate=gate_damping,
    )


class _Integrator:
    """The compiled kernel bound to one system and one frequency."""

    def __init__(self, system: NltvSystem, f: float, options: NltvOptions) -> None:
        self.n_steps = system.steps_per_cycle(f, options)
        self.inputs = kernel_inputs(system, f, self.n_steps, options.gate_damping)
        self.omega = self.inputs.omega
        self.dt = self.inputs.dt
        self.n_if = system.tables(self.n_steps).n_interfaces

    def cycles(self, y: FloatArray, n: int) -> FloatArray:
        empty_s, empty_f = np.empty((0, N_STATE)), np.empty((0, self.n_if))
        p: FloatArray = integrate_cycles(y, n, self.inputs, n, empty_s, empty_f)
        return p

    def maps(self, ys: FloatArray) -> FloatArray:
        out: FloatArray = poincare_map_batch(ys, 1, self.inputs)
        return out

    def record(self, y: FloatArray, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        n_rec = n * self.n_steps
        state, force = np.empty((n_rec, N_STATE)), np.empty((n_rec, self.n_if))
        p = integrate_cycles(y, n, self.inputs, 0, state, force)
        return state, force, p[-1]


def _scales(system: NltvSystem, ref: float) -> FloatArray:
    diag = np.concatenate([np.diag(system.energy_matrix), 1.0 / system.minv])
    return np.asarray(ref / np.sqrt(np.maximum(diag, 1e-300)), dtype=np.float64)


def _floquet(phi: FloatArray) -> float:
    mu = np.linalg.eigvals(phi)
    rigid = np.argsort(np.abs(mu - 1.0))[:2]
    rest = np.delete(mu, rigid)
    return float(np.max(np.abs(rest))) if rest.size else 0.0


def _shoot(
    integ: _Integrator, system: NltvSystem, y: FloatArray, ref: float, options: NltvOptions
) -> tuple[FloatArray, int, int, float, float]:
    """Safeguarded chord-Newton on P(y) = y.

    The monodromy is refreshed when convergence is slow; a step is bounded in energy norm by
    ``STEP_LIMIT`` × (‖y − y_static‖_E + ‖y_static‖_E), and a step that makes the residual
    worse than the best so far is halved (the map is only piecewise smooth once teeth
    separate). Returns (state one cycle after the best iterate, cycles, iterations, its
    residual, Floquet modulus).
    """
    eps = FD_STEP * _scales(system, ref)
    cycles, floquet = 0, float("nan")
    a: FloatArray | None = None
    best_y, best_py, best = y, y, float("inf")
    previous = float("inf")
    iterations = 0
    for iterations in range(1, options.newton_iterations + 1):  # noqa: B007 (returned)
        if a is None:
            rows = np.vstack([y, y + np.diag(eps)])
            out = integ.maps(rows)
            cycles += rows.shape[0]
            py = out[0]
            phi = ((out[1:] - py) / eps[:, None]).T
            a = phi - np.eye(N_STATE)
            floquet = _floquet(phi)
        else:
            py = integ.maps(y[None, :])[0]
            cycles += 1
        r = py - y
        residual = float(system.energy_norm(r) / ref)
        if not np.isfinite(residual):
            break
        if residual < best:
            best_y, best_py, best = y, py, residual
        if residual < options.tolerance:
            break
        if residual > best:
            y = best_y + 0.5 * (y - best_y)  # overshoot: back off toward the best
            continue
        if residual > 0.5 * previous:
            a = None  # slow: refresh the monodromy next time
        previous = residual
        if a is None:
            continue
        step, *_ = np.linalg.lstsq(a, -r, rcond=1e-12)
        size = float(system.energy_norm(step))
        limit = STEP_LIMIT * (float(system.energy_norm(y - system.static_state)) + ref)
        if size > limit:
            step *= limit / size
        y = y + step
    return best_py, cycles, iterations, best, floquet


def _period(
    samples: list[FloatArray], system: NltvSystem, ref: float, options: NltvOptions
) -> tuple[int, float]:
    """Smallest n with ``converged_cycles`` consecutive small Poincaré distances, and the
    latest distance at period 1."""
    arr = np.array(samples)
    last = float("inf")
    for n in range(1, options.max_period + 1):
        if arr.shape[0] < n + options.converged_cycles:
            break
        d = system.energy_norm(arr[n:] - arr[:-n]) / ref
        if n == 1:
            last = float(d[-1])
        if np.all(d[-options.converged_cycles :] < options.tolerance):
            return n, float(d[-1])
    return 0, last


def _classify(
    period: int,
    history: list[float],
    floquet: float,
    cycles: int,
    residual: float,
    options: NltvOptions,
) -> tuple[StatusName, str]:
    """Status of a point from its Poincaré distances (one per chunk of cycles).

    "non_periodic" only when the distance has stopped shrinking although the orbit's slowest
    Floquet multiplier μ (from shooting) would have shrunk it by at least half over the same
    span: a lightly damped driveline mode (μ ≈ 0.9997 per cycle) is slow, not chaotic.
    """
    if period:
        return "periodic", f"period-{period} response"
    half = len(history) // 2
    span = half * CHUNK_CYCLES
    expected = floquet**span if np.isfinite(floquet) and floquet < 1.0 else 0.0
    if half >= 4 and expected < 0.5 and min(history[half:]) > 0.5 * min(history[:half]):
        return "non_periodic", (
            f"no period ≤ {options.max_period} within {cycles} cycles and the Poincaré distance "
            f"stopped shrinking ({residual:.2e}): quasi-periodic or chaotic"
        )
    slow = (
        f"; the slowest Floquet multiplier {floquet:.5f} needs ~"
        f"{int(np.log(options.tolerance) / np.log(floquet))} cycles to decay"
        if 0.0 < expected
        else ""
    )
    return "max_cycles", (
        f"still converging after {cycles} cycles (Poincaré distance {residual:.2e}){slow}"
    )


def solve_point(
    system: NltvSystem,
    mesh_frequency_hz: float,
    options: NltvOptions | None = None,
    y0: FloatArray | None = None,
) -> SteadyState:
    """Steady-state response at one mesh frequency (see module docstring).

    Parameters
    ----------
    system : NltvSystem
    mesh_frequency_hz : float, Hz
    options : NltvOptions, optional
    y0 : shape (28,), optional
        Starting state at roll φ_0 (a previous point's final state, for continuation).
    """
    opts = options or NltvOptions()
    integ = _Integrator(system, mesh_frequency_hz, opts)
    ref = float(system.energy_norm(system.static_state)) or 1.0
    y = np.array(system.static_state if y0 is None else y0, dtype=np.float64)
    samples = list(integ.cycles(y, opts.warmup_cycles)) if opts.warmup_cycles else [y]
    y, cycles, iterations, floquet = samples[-1], opts.warmup_cycles, 0, float("nan")
    if opts.shooting and opts.newton_iterations:
        y, used, iterations, _, floquet = _shoot(integ, system, y, ref, opts)
        cycles += used
        samples = [y]
    period, residual = 0, float("inf")
    history: list[float] = []
    while cycles < opts.max_cycles:
        chunk = integ.cycles(y, CHUNK_CYCLES)
        cycles += CHUNK_CYCLES
        samples.extend(chunk[1:])
        samples = samples[-(opts.max_period + opts.converged_cycles + 1) :]
        y = samples[-1]
        period, residual = _period(samples, system, ref, opts)
        history.append(residual)
        if period:
            break
    status, message = _classify(period, history, floquet, cycles, residual, opts)
    n_rec = (
        opts.record_cycles if period <= 1 else period * int(np.ceil(opts.record_cycles / period))
    )
    state, force, final = integ.record(y, n_rec)
    n = state.shape[0]
    return SteadyState(
        mesh_frequency_hz=float(mesh_frequency_hz),
        pinion_speed=integ.omega,
        steps_per_cycle=integ.n_steps,
        dt=integ.dt,
        status=status,
        period=period,
        cycles=cycles + n_rec,
        newton_iterations=iterations,
        residual=residual,
        floquet_modulus=floquet,
        time=np.asarray(np.arange(n) * integ.dt, dtype=np.float64),
        roll_rows=(2 * (np.arange(n) % integ.n_steps)).astype(np.int64),
        state=state,
        force=force,
        final_state=final,
        message=message,
        gate_damping=opts.gate_damping,
    )
