"""Benchmark of the NLTV steady-state sweep against a plain ``solve_ivp`` baseline.

The standard case: the reference design, built-in LTCA at nominal torque, multi-point mesh,
``--points`` mesh frequencies (default 200, linear from 100 to 5000 Hz), each solved to steady
state plus 32 recorded cycles by :func:`solver.nltv.steady.solve_point` (fixed-step RK4 in roll
angle, chord-Newton shooting on the Poincaré map, verification). The points run in parallel on
threads (the numba kernels are ``nogil``): through ``solver.nltv.sweep.sweep`` when that module
exists, else a ``ThreadPoolExecutor`` over ``solve_point``.

The baseline (``benchmarks/baseline_solve_ivp.py``) integrates the same equations with
``scipy.integrate.solve_ivp`` at ``rtol = 1e-8`` on ``--baseline-points`` of the sweep's points
(spread over the range, with the two highest RMS-DTE peaks), twice per point:

* brute force from the static state, cycle by cycle, with the same Poincaré test (capped in
  cycles and wall time: the lightly damped driveline modes need thousands of cycles at high
  mesh frequency), then 32 recorded cycles;
* warm-started from the fixed-step solver's converged periodic state: the 32 recorded cycles
  only. This isolates the accuracy comparison from the transient.

Printed: setup and JIT times, the sweep wall time (median of ``--repeats``), time per point,
statuses, cycles and steps per point, the per-point comparison, the speed ratios, the largest
relative RMS-DTE difference, and a flop-count estimate against the achieved rate.

Run from the repository root::

    python benchmarks/nltv_sweep.py [--points 200] [--baseline-points 6]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

ROOT = Path(__file__).resolve().parents[1]
# the repository root first: run as a script, sys.path[0] is benchmarks/, and a stale editable
# install can then resolve ``solver`` as a namespace package without its data files
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

if TYPE_CHECKING:
    from benchmarks.baseline_solve_ivp import BaselineResult
    from solver.nltv.steady import SteadyState
    from solver.nltv.system import NltvOptions, NltvSystem

FloatArray = npt.NDArray[np.float64]

#: Recorded steady-state cycles per point (the issue's standard case).
RECORD_CYCLES = 32
#: Step refinement of the orbit that starts the "refined" baseline run.
REFINE = 8
#: Targets of the issue.
TARGET_RATIO = 100.0
TARGET_RMS_DIFF = 5e-3
TARGET_SWEEP_S = 10.0
#: Short labels of the baseline's statuses in the printed table.
STATUS_LABELS = {"periodic": "periodic", "max_cycles": "cap n", "time_budget": "cap t"}


# --------------------------------------------------------------------------------------------
# set-up


def build_system(constant: bool) -> tuple[NltvSystem, dict[str, float], str]:
    """The standard case's NLTV system; returns it, setup timings (s) and a description.

    ``constant``: the constant-mesh fallback (mean mesh, 1 µm harmonic TE) instead of the
    built-in LTCA and multi-point synthesis.
    """
    from solver.mesh_params import constant_mesh
    from solver.nltv.system import build_nltv_system
    from solver.reference import reference_design

    times: dict[str, float] = {}
    t0 = time.perf_counter()
    d = reference_design()
    if not constant:
        try:
            from solver.ltca.builtin import generate_ltca
            from solver.synthesis import synthesize
        except ImportError as exc:  # pragma: no cover - depends on the colleague's module
            print(f"built-in LTCA not importable ({exc}); using the constant mesh")
            constant = True
    if constant:
        system = build_nltv_system(d, constant_mesh(d), te_amplitude=np.array([1e-6 + 0j]))
        times["system"] = time.perf_counter() - t0
        return system, times, "constant mean mesh, 1 µm harmonic TE"
    ltca = generate_ltca(d, [d.operating.pinion_torque])
    t1 = time.perf_counter()
    table = synthesize(ltca, d, model="multi")
    t2 = time.perf_counter()
    system = build_nltv_system(d, table)
    t3 = time.perf_counter()
    times.update(ltca=t1 - t0, synthesis=t2 - t1, system=t3 - t2)
    desc = (
        f"reference design, built-in LTCA at {d.operating.pinion_torque:g} N·m, multi-point mesh "
        f"({table.n_interfaces} interfaces, contact ratio {table.contact_ratio:.2f})"
    )
    return system, times, desc


def rms_dte(system: NltvSystem, s: SteadyState) -> float:
    """RMS of the translational DTE fluctuation over the recorded cycles, m."""
    return float(np.std(s.state[:, :14] @ system.h_reference))


# --------------------------------------------------------------------------------------------
# the sweep


@dataclass
class SweepRun:
    """One timed sweep: the states, the wall time, per-point times where known."""

    states: list[SteadyState]
    wall_s: float
    tables_s: float
    point_s: list[float] | None
    engine: str


def run_sweep(
    make_system: Callable[[], NltvSystem],
    freqs: FloatArray,
    options: NltvOptions,
    workers: int,
    engine: str,
) -> tuple[SweepRun, NltvSystem]:
    """Solve every point of ``freqs`` on a fresh system (its mesh tables are built inside the
    timed region, as a sweep must)."""
    from solver.nltv.steady import solve_point

    system = make_system()
    sweep_fn: Callable[..., Any] | None = None
    if engine in ("auto", "sweep"):
        try:
            from solver.nltv.sweep import sweep as sweep_fn
        except ImportError:
            if engine == "sweep":
                raise
    if sweep_fn is not None:
        t0 = time.perf_counter()
        result = sweep_fn(system, freqs, mode="independent", options=options, workers=workers)
        wall = time.perf_counter() - t0
        states = list(result.sweeps["independent"])
        engine_name = f"solver.nltv.sweep.sweep(mode='independent', workers={workers})"
        return SweepRun(states, wall, float("nan"), None, engine_name), system

    def one(f: float) -> tuple[SteadyState, float]:
        t = time.perf_counter()
        s = solve_point(system, f, options)
        return s, time.perf_counter() - t

    t0 = time.perf_counter()
    # the mesh tables of each step count, built once up front (threads would race to build them)
    for n in sorted({system.steps_per_cycle(float(f), options) for f in freqs}):
        system.tables(n)
    t1 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        out = list(pool.map(one, [float(f) for f in freqs]))
    wall = time.perf_counter() - t0
    engine_name = f"ThreadPoolExecutor({workers}) over solve_point"
    return SweepRun([s for s, _ in out], wall, t1 - t0, [t for _, t in out], engine_name), system


# --------------------------------------------------------------------------------------------
# flop count (from solver/nltv/kernel.py and solver/nltv/contact.py as written)


@dataclass(frozen=True)
class FlopModel:
    """Floating-point operations of one RK4 step, counted from ``kernel._rhs``, the contact law
    it inlines (``contact.contact_force``) and ``kernel.integrate_cycles``.

    Per RHS: the dense structural term ``acc -= K[i,j] y[j] + D[i,j] ẏ[j]`` is 4 flops per
    (i, j), 4·196 = 784; M⁻¹ 14; per interface in contact: x and ẋ (two 14-dot products, 56),
    −Ω_p e' (1), the force (k x + c ẋ, 3, +1 for back contact), the scatter
    ``dy −= F h̃`` (28). Per step: 4 RHS, the three stage states y + a·k (3·2·28 = 168) and the
    update y += dt/6 (k1 + 2k2 + 2k3 + k4) (7·28 = 196). The "sparse" count keeps only the
    structurally non-zero entries of K, D(Ω_p) and h̃.
    """

    active: float
    nnz_kd: int
    nnz_h: float

    @property
    def dense_rhs(self) -> float:
        return 4 * 196 + 14 + self.active * (56 + 1 + 4 + 28)

    @property
    def sparse_rhs(self) -> float:
        return 2 * self.nnz_kd + 14 + self.active * (4 * self.nnz_h + 1 + 4 + 2 * self.nnz_h)

    @property
    def dense_step(self) -> float:
        return 4 * self.dense_rhs + 168 + 196

    @property
    def sparse_step(self) -> float:
        return 4 * self.sparse_rhs + 168 + 196


def flop_model(system: NltvSystem, n_steps: int, omega: float) -> FlopModel:
    """The flop model at ``n_steps`` per cycle (interfaces in contact averaged over rows)."""
    tb = system.tables(n_steps)
    active = float(np.mean(np.sum(tb.stiffness != 0.0, axis=1)))
    d = system.damping + omega * system.gyroscopic_unit
    nnz_kd = int(np.count_nonzero(system.stiffness) + np.count_nonzero(d))
    on = tb.stiffness != 0.0
    nnz_h = float(np.mean(np.count_nonzero(tb.h, axis=2)[on])) if on.any() else 0.0
    return FlopModel(active, nnz_kd, nnz_h)


def cpu_info() -> dict[str, Any]:
    """Model, clock, SIMD and a nominal double-precision peak of this machine."""
    info: dict[str, Any] = {"model": platform.processor() or "unknown", "mhz": float("nan")}
    flags: set[str] = set()
    family = model = ""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key, value = key.strip(), value.strip()
        if key == "model name":
            info["model"] = value
        elif key == "cpu MHz" and np.isnan(info["mhz"]):
            info["mhz"] = float(value)
        elif key == "flags" and not flags:
            flags = set(value.split())
        elif key == "cpu family" and not family:
            family = value
        elif key == "model" and not model:
            model = value
    info["family_model"] = f"{family}/{model}"
    info["cores"] = os.cpu_count() or 1
    # AMD family 23 (Zen 1/2): Zen 1 splits 256-bit ops into two 128-bit halves, 2 FMA pipes
    # give 8 DP flop/cycle; Zen 2+ and Intel AVX2 cores give 16. Scalar: 4 flop/cycle.
    vector = 16.0
    if family == "23" and model in {"1", "8", "17", "24"}:
        vector = 8.0
    if "avx2" not in flags:
        vector = 4.0
    info["simd"] = ",".join(sorted(flags & {"avx", "avx2", "fma", "avx512f"}))
    info["peak_vector_gflops_core"] = info["mhz"] * 1e-3 * vector
    info["peak_scalar_gflops_core"] = info["mhz"] * 1e-3 * 4.0
    return info


def provenance() -> dict[str, str]:
    """Commit and working-tree state of the code measured."""

    def git(*args: str) -> str:
        try:
            out = subprocess.run(
                ["git", *args], cwd=ROOT, capture_output=True, text=True, check=True, timeout=10
            )
        except (OSError, subprocess.SubprocessError):
            return "?"
        return out.stdout.strip()

    dirty = git("status", "--porcelain", "--", "solver")
    return {
        "commit": git("rev-parse", "--short", "HEAD"),
        "solver_dirty": ", ".join(line[3:] for line in dirty.splitlines()) or "clean",
    }


# --------------------------------------------------------------------------------------------
# baseline points


def refine_sweep(
    system: NltvSystem, states: Sequence[SteadyState], options: NltvOptions, workers: int
) -> list[SteadyState]:
    """Every point of a sweep again with ``REFINE`` × its steps per cycle (on threads)."""
    from solver.nltv.steady import solve_point

    def one(s: SteadyState) -> SteadyState:
        fine = replace(options, steps_per_cycle=REFINE * s.steps_per_cycle)
        return solve_point(system, s.mesh_frequency_hz, fine)

    for n in sorted({REFINE * s.steps_per_cycle for s in states}):
        system.tables(n)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, states))


def pick_baseline_points(freqs: FloatArray, rms: FloatArray, n: int) -> list[int]:
    """``n`` sweep indices: the two highest local maxima of the RMS DTE, the rest spread
    evenly over the range (ends included)."""
    if n >= freqs.size:
        return list(range(freqs.size))
    interior = np.flatnonzero((rms[1:-1] > rms[:-2]) & (rms[1:-1] >= rms[2:])) + 1
    peaks = [int(i) for i in interior[np.argsort(rms[interior])[::-1]][: min(2, n)]]
    chosen = set(peaks)
    k = n - len(chosen)
    for i in np.linspace(0, freqs.size - 1, max(k, 0)).round().astype(int):
        j = int(i)
        while j in chosen and j + 1 < freqs.size:
            j += 1
        chosen.add(j)
    return sorted(chosen)[:n]


@dataclass
class PointComparison:
    """Ours against the baseline at one frequency."""

    f: float
    ours_s: float
    ours_record_s: float
    ours_rms: float
    ours_status: str
    ours_cycles: int
    warm: BaselineResult
    warm_drift: float
    refined: BaselineResult
    refined_drift: float
    brute: BaselineResult | None = None


def drift(system: NltvSystem, start: FloatArray, end: FloatArray) -> float:
    """‖end − start‖_E relative to the static state: how far a start is from periodic."""
    ref = float(system.energy_norm(system.static_state)) or 1.0
    return float(system.energy_norm(end - start)) / ref


def rel(ours: float, base: BaselineResult) -> float:
    """Relative difference of our RMS DTE from the baseline's."""
    return ours / base.rms_dte - 1.0


def time_ours(
    system: NltvSystem, f: float, options: NltvOptions, repeats: int
) -> tuple[float, float, SteadyState]:
    """Median serial time of ``solve_point`` and of its 32-cycle recording alone."""
    from solver.nltv.steady import solve_point

    times, s = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        s = solve_point(system, f, options)
        times.append(time.perf_counter() - t)
    assert s is not None
    record = float("nan")
    try:  # the recording alone, through the solver's own integrator binding
        from solver.nltv.steady import _Integrator

        integ = _Integrator(system, f, options)
        rec = []
        for _ in range(repeats):
            t = time.perf_counter()
            integ.record(s.final_state, RECORD_CYCLES)
            rec.append(time.perf_counter() - t)
        record = statistics.median(rec)
    except (ImportError, AttributeError, TypeError):  # pragma: no cover - private API moved
        pass
    return statistics.median(times), record, s


# --------------------------------------------------------------------------------------------
# main


def _cache_hits(fn: Any) -> int:
    """Numba on-disk cache hits of a dispatcher (0 when it keeps no statistics)."""
    stats = getattr(fn, "stats", None)
    return int(sum(stats.cache_hits.values())) if stats is not None else 0


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--points", type=int, default=200, help="mesh frequencies in the sweep")
    p.add_argument("--fmin", type=float, default=100.0, help="lowest mesh frequency, Hz")
    p.add_argument("--fmax", type=float, default=5000.0, help="highest mesh frequency, Hz")
    p.add_argument("--repeats", type=int, default=3, help="timed sweeps (median reported)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="sweep threads")
    p.add_argument(
        "--engine",
        choices=("auto", "sweep", "pool"),
        default="auto",
        help="solver.nltv.sweep if present (auto), required (sweep), or a thread pool (pool)",
    )
    p.add_argument(
        "--min-steps",
        type=int,
        default=None,
        help="NltvOptions.min_steps_per_cycle (default: the solver default)",
    )
    p.add_argument("--baseline-points", type=int, default=6, help="points for the baseline")
    p.add_argument("--method", choices=("RK45", "DOP853"), default="RK45")
    p.add_argument("--rtol", type=float, default=1e-8)
    p.add_argument(
        "--baseline-max-cycles", type=int, default=3000, help="cap on brute-force cycles"
    )
    p.add_argument(
        "--baseline-budget",
        type=float,
        default=90.0,
        help="cap on one brute-force transient's wall time, s",
    )
    p.add_argument(
        "--no-scan",
        action="store_true",
        help=f"skip the self-convergence scan (every point again at {REFINE}× the steps)",
    )
    p.add_argument("--no-brute-force", action="store_true", help="warm-started baseline only")
    p.add_argument("--constant-mesh", action="store_true", help="constant-mesh fallback case")
    p.add_argument(
        "--cold-jit", action="store_true", help="compile into an empty numba cache (cold JIT)"
    )
    p.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.cold_jit:
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="hypodyn-numba-")
    from rich.console import Console
    from rich.table import Table

    from benchmarks.baseline_solve_ivp import solve_point_ivp
    from solver.nltv import kernel
    from solver.nltv.steady import solve_point
    from solver.nltv.system import NltvOptions

    console = Console(highlight=False, width=150)
    cpu = cpu_info()
    prov = provenance()
    import numba
    import scipy

    console.print(
        f"[bold]hypodyn NLTV sweep benchmark[/]  {datetime.now(UTC):%Y-%m-%d %H:%M} UTC\n"
        f"CPU {cpu['model']} (family/model {cpu['family_model']}), {cpu['cores']} cores, "
        f"{cpu['mhz']:.0f} MHz, {cpu['simd']}; Python {platform.python_version()}, "
        f"numpy {np.__version__}, scipy {scipy.__version__}, numba {numba.__version__}\n"
        f"code: commit {prov['commit']}, uncommitted in solver/: {prov['solver_dirty']}"
    )
    options = NltvOptions(record_cycles=RECORD_CYCLES)
    if args.min_steps is not None:
        options = NltvOptions(record_cycles=RECORD_CYCLES, min_steps_per_cycle=args.min_steps)
    console.print(
        f"options: min_steps_per_cycle {options.min_steps_per_cycle}, max_phase_per_step "
        f"{options.max_phase_per_step}, tolerance {options.tolerance:g}, record_cycles "
        f"{options.record_cycles}"
    )
    freqs = np.linspace(args.fmin, args.fmax, args.points)

    # set-up and JIT
    system, setup, desc = build_system(args.constant_mesh)
    console.print(f"case: {desc}; ω_max = {system.omega_max / (2 * np.pi):.0f} Hz")
    console.print("set-up: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in setup.items()))
    f_jit = float(freqs[-1])
    system.tables(system.steps_per_cycle(f_jit, options))
    t = time.perf_counter()
    solve_point(system, f_jit, options)
    first = time.perf_counter() - t
    t = time.perf_counter()
    solve_point(system, f_jit, options)
    second = time.perf_counter() - t
    hits = sum(_cache_hits(fn) for fn in (kernel.integrate_cycles, kernel.poincare_map_batch))
    jit_source = "numba cache hit" if hits else "compiled (cache miss)"
    console.print(
        f"JIT: first solve_point {first:.2f} s, second {second * 1e3:.1f} ms → "
        f"compile/load overhead {first - second:.2f} s ({jit_source})"
    )

    def make_system() -> NltvSystem:
        return build_system(args.constant_mesh)[0]

    # the timed sweeps
    runs: list[SweepRun] = []
    for r in range(args.repeats):
        run, sweep_system = run_sweep(make_system, freqs, options, args.workers, args.engine)
        runs.append(run)
        tables = "" if np.isnan(run.tables_s) else f"; mesh tables {run.tables_s * 1e3:.0f} ms"
        console.print(f"sweep {r + 1}/{args.repeats}: {run.wall_s:.2f} s ({run.engine}{tables})")
    walls = [r.wall_s for r in runs]
    wall = statistics.median(walls)
    best = runs[walls.index(wall)]
    states = best.states
    rms = np.array([rms_dte(sweep_system, s) for s in states])
    per_point = best.point_s
    pool_wall = float("nan")
    if per_point is None:  # the sweep engine does not time its points: one instrumented pass
        pool_run, _ = run_sweep(make_system, freqs, options, args.workers, "pool")
        per_point, pool_wall = pool_run.point_s, pool_run.wall_s
        console.print(
            f"per-point times from one instrumented pass ({pool_run.engine}): "
            f"wall {pool_wall:.2f} s"
        )
    statuses = Counter(
        f"{s.status}" + (f" (period {s.period})" if s.status == "periodic" else "") for s in states
    )
    cycles = np.array([s.cycles for s in states])
    steps = np.array([s.cycles * s.steps_per_cycle for s in states])
    spc = Counter(s.steps_per_cycle for s in states)
    newton = np.array([s.newton_iterations for s in states])

    # flops
    total_dense = total_sparse = total_record = 0.0
    for s in states:
        fm = flop_model(sweep_system, s.steps_per_cycle, s.pinion_speed)
        n = s.cycles * s.steps_per_cycle
        total_dense += n * fm.dense_step
        total_sparse += n * fm.sparse_step
        total_record += RECORD_CYCLES * s.steps_per_cycle * fm.sparse_step
    fm_hi = flop_model(
        sweep_system, spc.most_common(1)[0][0], sweep_system.pinion_speed(float(freqs[-1]))
    )
    achieved = total_dense / wall * 1e-9

    table = Table(title=f"Sweep: {args.points} points, {args.fmin:g}–{args.fmax:g} Hz")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_row("wall time of the full sweep (median)", f"{wall:.3f} s")
    table.add_row("  all repeats", ", ".join(f"{w:.3f}" for w in walls) + " s")
    table.add_row("throughput per point (wall / points)", f"{wall / args.points * 1e3:.2f} ms")
    if per_point:
        table.add_row(
            "time per point on its thread: median / mean / max"
            + ("" if np.isnan(pool_wall) else " (instrumented pass)"),
            f"{np.median(per_point) * 1e3:.2f} / {np.mean(per_point) * 1e3:.2f} / "
            f"{np.max(per_point) * 1e3:.1f} ms",
        )
    table.add_row("statuses", ", ".join(f"{v} {k}" for k, v in sorted(statuses.items())))
    table.add_row(
        "cycles per point: min / median / max",
        f"{cycles.min()} / {np.median(cycles):.0f} / {cycles.max()}",
    )
    table.add_row("Newton iterations: median / max", f"{np.median(newton):.0f} / {newton.max()}")
    table.add_row(
        "steps per cycle (points)", ", ".join(f"{k}: {v}" for k, v in sorted(spc.items()))
    )
    table.add_row(
        "RK4 steps per point: median / mean",
        f"{np.median(steps):.0f} / {np.mean(steps):.0f}",
    )
    table.add_row(
        "flops per RHS (dense, as coded / sparse nnz)",
        f"{fm_hi.dense_rhs:.0f} / {fm_hi.sparse_rhs:.0f}  ({fm_hi.active:.2f} interfaces in "
        f"contact, nnz(K)+nnz(D) = {fm_hi.nnz_kd}, nnz(h̃) = {fm_hi.nnz_h:.0f})",
    )
    table.add_row(
        "flops per RK4 step (dense / sparse)", f"{fm_hi.dense_step:.0f} / {fm_hi.sparse_step:.0f}"
    )
    table.add_row(
        "work of the sweep (dense / sparse / recording-only floor)",
        f"{total_dense * 1e-9:.2f} / {total_sparse * 1e-9:.2f} / {total_record * 1e-9:.3f} Gflop",
    )
    table.add_row(
        "achieved rate (dense flops / wall)",
        f"{achieved:.2f} Gflop/s = {achieved / args.workers:.2f} per core",
    )
    table.add_row(
        "nominal peak per core (scalar / SIMD)",
        f"{cpu['peak_scalar_gflops_core']:.1f} / {cpu['peak_vector_gflops_core']:.1f} Gflop/s",
    )
    table.add_row(
        "time per RK4 step (per core)",
        f"{wall * args.workers / steps.sum() * 1e6:.2f} µs",
    )
    console.print(table)

    # self-convergence over the whole sweep: every point again at REFINE × the steps
    scan: dict[str, Any] = {}
    if not args.no_scan:
        t = time.perf_counter()
        fine_states = refine_sweep(sweep_system, states, options, args.workers)
        scan_s = time.perf_counter() - t
        ok = [
            (s.mesh_frequency_hz, r, rms_dte(sweep_system, fs))
            for s, r, fs in zip(states, rms, fine_states, strict=True)
            if s.status == "periodic" and fs.status == "periodic" and s.period == fs.period
        ]
        errs = np.array([r / rf - 1.0 for _, r, rf in ok])
        worst = int(np.argmax(np.abs(errs)))
        scan = {
            "refine": REFINE,
            "compared": len(ok),
            "max_abs": float(np.abs(errs[worst])),
            "at_hz": float(ok[worst][0]),
            "median_abs": float(np.median(np.abs(errs))),
            "over_target": int(np.sum(np.abs(errs) > TARGET_RMS_DIFF)),
            "wall_s": scan_s,
        }
        console.print(
            f"self-convergence: RMS DTE against the same sweep at {REFINE}× the steps "
            f"({len(ok)} points compared, {scan_s:.1f} s): max |Δ| {scan['max_abs']:.3%} at "
            f"{scan['at_hz']:.1f} Hz, median {scan['median_abs']:.3%}, "
            f"{scan['over_target']} points over {TARGET_RMS_DIFF:.1%}"
        )

    # baseline
    idx = pick_baseline_points(freqs, rms, args.baseline_points)
    # prebuild the baseline's dense table (not timed for either side)
    from benchmarks.baseline_solve_ivp import dense_grid_steps

    sweep_system.tables(dense_grid_steps(sweep_system))
    comps: list[PointComparison] = []
    for i in idx:
        f = float(freqs[i])
        ours_s, ours_rec, s = time_ours(sweep_system, f, options, 3)
        warm = solve_point_ivp(
            sweep_system,
            f,
            steps_per_cycle=s.steps_per_cycle,
            y0=s.final_state,
            method=args.method,
            rtol=args.rtol,
            record_cycles=RECORD_CYCLES,
            transient=False,
        )
        # the same, started from the periodic orbit of the fixed-step solver at REFINE × the
        # steps: within ~1e-5 of the baseline's own orbit, so the slowly decaying driveline
        # modes do not carry our discretisation error into the baseline's recording
        fine = solve_point(
            sweep_system,
            f,
            replace(options, steps_per_cycle=REFINE * s.steps_per_cycle),
        )
        refined = solve_point_ivp(
            sweep_system,
            f,
            steps_per_cycle=s.steps_per_cycle,
            y0=fine.final_state,
            method=args.method,
            rtol=args.rtol,
            record_cycles=RECORD_CYCLES,
            transient=False,
        )
        comp = PointComparison(
            f,
            ours_s,
            ours_rec,
            rms_dte(sweep_system, s),
            s.status,
            s.cycles,
            warm,
            drift(sweep_system, s.final_state, warm.final_state),
            refined,
            drift(sweep_system, fine.final_state, refined.final_state),
        )
        if not args.no_brute_force:
            comp.brute = solve_point_ivp(
                sweep_system,
                f,
                steps_per_cycle=s.steps_per_cycle,
                method=args.method,
                rtol=args.rtol,
                max_cycles=args.baseline_max_cycles,
                time_budget_s=args.baseline_budget,
                record_cycles=RECORD_CYCLES,
            )
        comps.append(comp)
        b = comp.brute
        console.print(
            f"  baseline at {f:7.1f} Hz: ours {ours_s * 1e3:.1f} ms, warm {warm.wall_s:.2f} s"
            + (
                f", brute force {b.wall_s:.1f} s ({b.status}, {b.transient_cycles} cycles)"
                if b
                else ""
            )
        )

    bt = Table(
        title=f"Baseline: solve_ivp {args.method}, rtol {args.rtol:g}, numpy RHS; "
        "Δ = RMS_ours / RMS_baseline − 1; drift = ‖y(32T) − y(0)‖_E / ‖y_s‖_E; "
        "cap n / cap t: brute force stopped by the cycle / wall-time cap"
    )
    for col in (
        "f_m Hz",
        "ours ms",
        "ours cyc",
        "RMS ours µm",
        "warm s",
        "warm drift",
        "warm Δ",
        "refined drift",
        "refined Δ",
        "brute s",
        "brute status",
        "brute cyc",
        "brute resid",
        "brute Δ",
    ):
        bt.add_column(col, justify="right")
    for c in comps:
        b = c.brute
        bt.add_row(
            f"{c.f:.1f}",
            f"{c.ours_s * 1e3:.1f}",
            f"{c.ours_cycles}",
            f"{c.ours_rms * 1e6:.4f}",
            f"{c.warm.wall_s:.2f}",
            f"{c.warm_drift:.1e}",
            f"{rel(c.ours_rms, c.warm):+.3%}",
            f"{c.refined_drift:.1e}",
            f"{rel(c.ours_rms, c.refined):+.3%}",
            f"{b.wall_s:.1f}" if b else "-",
            STATUS_LABELS.get(b.status, b.status) if b else "-",
            f"{b.transient_cycles}" if b else "-",
            f"{b.residual:.1e}" if b else "-",
            f"{rel(c.ours_rms, b):+.3%}" if b else "-",
        )
    console.print(bt)

    ours_med = statistics.median(c.ours_s for c in comps)
    rec_med = statistics.median(c.ours_record_s for c in comps)
    warm_med = statistics.median(c.warm.wall_s for c in comps)
    warm_diff = max(abs(rel(c.ours_rms, c.warm)) for c in comps)
    refined_diff = max(abs(rel(c.ours_rms, c.refined)) for c in comps)
    summary = Table(title="Summary")
    summary.add_column("figure")
    summary.add_column("value", justify="right")
    summary.add_column("target", justify="right")
    summary.add_row("full sweep wall time", f"{wall:.2f} s", f"< {TARGET_SWEEP_S:g} s")
    summary.add_row(
        "ours per point, serial, at the baseline points (median)", f"{ours_med * 1e3:.1f} ms", ""
    )
    summary.add_row("ours, 32 recorded cycles alone (median)", f"{rec_med * 1e3:.2f} ms", "")
    summary.add_row("baseline warm-started, 32 cycles (median)", f"{warm_med:.2f} s", "")
    summary.add_row("ratio warm baseline / ours full point", f"{warm_med / ours_med:.0f}×", "")
    summary.add_row(
        "ratio warm baseline / ours recording (like for like)", f"{warm_med / rec_med:.0f}×", ""
    )
    summary.add_row(
        "largest |Δ RMS DTE|, warm-started from our orbit (biased toward ours)",
        f"{warm_diff:.3%}",
        "",
    )
    summary.add_row(
        f"largest |Δ RMS DTE|, started from the {REFINE}×-step orbit (the accuracy figure)",
        f"{refined_diff:.3%}",
        f"≤ {TARGET_RMS_DIFF:.1%}",
    )
    if scan:
        summary.add_row(
            f"largest |Δ RMS DTE| over all points against {REFINE}× the steps (self-convergence)",
            f"{scan['max_abs']:.3%} at {scan['at_hz']:.0f} Hz",
            f"≤ {TARGET_RMS_DIFF:.1%}",
        )
    figures: dict[str, Any] = {
        "date": f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC",
        "cpu": cpu,
        "provenance": prov,
        "case": desc,
        "min_steps_per_cycle": options.min_steps_per_cycle,
        "setup_s": setup,
        "jit_first_s": first,
        "jit_second_s": second,
        "jit_source": jit_source,
        "sweep_walls_s": walls,
        "sweep_wall_s": wall,
        "engine": best.engine,
        "per_point_s": {
            "median": float(np.median(per_point)) if per_point else None,
            "mean": float(np.mean(per_point)) if per_point else None,
        },
        "statuses": dict(statuses),
        "cycles": {
            "min": int(cycles.min()),
            "median": float(np.median(cycles)),
            "max": int(cycles.max()),
        },
        "steps_per_point_median": float(np.median(steps)),
        "flops": {
            "dense_rhs": fm_hi.dense_rhs,
            "sparse_rhs": fm_hi.sparse_rhs,
            "dense_step": fm_hi.dense_step,
            "sparse_step": fm_hi.sparse_step,
            "sweep_dense_gflop": total_dense * 1e-9,
            "sweep_sparse_gflop": total_sparse * 1e-9,
            "recording_floor_gflop": total_record * 1e-9,
            "achieved_gflops": achieved,
        },
        "sweep_points": [
            {
                "f": s.mesh_frequency_hz,
                "status": s.status,
                "period": s.period,
                "cycles": s.cycles,
                "newton": s.newton_iterations,
                "steps_per_cycle": s.steps_per_cycle,
                "rms_dte": float(r),
                "point_s": per_point[k] if per_point else None,
            }
            for k, (s, r) in enumerate(zip(states, rms, strict=True))
        ],
        "ours_point_median_s": ours_med,
        "ours_record_median_s": rec_med,
        "warm_median_s": warm_med,
        "warm_max_rel_rms_diff": warm_diff,
        "refined_max_rel_rms_diff": refined_diff,
        "self_convergence": scan,
        "points": [
            {
                "f": c.f,
                "ours_s": c.ours_s,
                "ours_record_s": c.ours_record_s,
                "ours_rms": c.ours_rms,
                "ours_cycles": c.ours_cycles,
                "warm_s": c.warm.wall_s,
                "warm_rms": c.warm.rms_dte,
                "warm_nfev": c.warm.nfev,
                "warm_drift": c.warm_drift,
                "refined_rms": c.refined.rms_dte,
                "refined_drift": c.refined_drift,
                "brute_s": c.brute.wall_s if c.brute else None,
                "brute_status": c.brute.status if c.brute else None,
                "brute_cycles": c.brute.transient_cycles if c.brute else None,
                "brute_rms": c.brute.rms_dte if c.brute else None,
                "brute_nfev": c.brute.nfev if c.brute else None,
                "brute_residual": c.brute.residual if c.brute else None,
            }
            for c in comps
        ],
    }
    if not args.no_brute_force:
        pairs = [(c, c.brute) for c in comps if c.brute is not None]
        brute_med = statistics.median(b.wall_s for _, b in pairs)
        capped = sum(b.status != "periodic" for _, b in pairs)
        diffs = [abs(rel(c.ours_rms, b)) for c, b in pairs]
        conv = [d for d, (_, b) in zip(diffs, pairs, strict=True) if b.status == "periodic"]
        brute_diff = max(conv, default=float("nan"))
        brute_all = max(diffs)
        brutes = [b for _, b in pairs]
        ratio = brute_med / ours_med
        summary.add_row(
            "baseline brute force per point (median)"
            + (f", {capped}/{len(brutes)} capped: a lower bound" if capped else ""),
            f"{brute_med:.1f} s",
            "",
        )
        summary.add_row(
            "ratio brute-force baseline / ours (per point)",
            f"{'≥ ' if capped else ''}{ratio:.0f}×",
            f"≥ {TARGET_RATIO:g}×",
        )
        summary.add_row(
            "ratio brute-force baseline / sweep throughput",
            f"{'≥ ' if capped else ''}{brute_med / (wall / args.points):.0f}×",
            "",
        )
        summary.add_row(
            "largest |Δ RMS DTE|, brute force, converged points",
            "n/a (none converged)" if np.isnan(brute_diff) else f"{brute_diff:.3%}",
            f"≤ {TARGET_RMS_DIFF:.1%}",
        )
        summary.add_row(
            "largest |Δ RMS DTE|, brute force, all (capped not at steady state)",
            f"{brute_all:.3%}",
            "",
        )
        figures.update(
            brute_median_s=brute_med,
            brute_capped=capped,
            brute_ratio=ratio,
            brute_max_rel_rms_diff_converged=brute_diff,
            brute_max_rel_rms_diff_all=brute_all,
        )
    console.print(summary)
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2, default=float))
        console.print(f"figures written to {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
