"""Choose the NLTV hot loop by measurement: the compiled per-point kernel (numba, nogil) against
the same RK4 written as batched numpy across all the points of a sweep.

Both integrate the reference design's multi-point mesh (built-in LTCA, 300 N·m) for the same
number of mesh cycles at 200 mesh frequencies with the same per-cycle step count, so their work
is identical; the script prints the time per point-step of each and their ratio.

    python benchmarks/numba_vs_numpy.py [--points 200] [--cycles 4]
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from solver.ltca.builtin import generate_ltca
from solver.nltv.contact import contact_force_array
from solver.nltv.kernel import integrate_cycles
from solver.nltv.steady import kernel_inputs
from solver.nltv.system import NltvOptions, NltvSystem, build_nltv_system
from solver.reference import reference_design
from solver.synthesis import synthesize


def numpy_batched(system: NltvSystem, freqs: np.ndarray, n_steps: int, cycles: int) -> np.ndarray:
    """RK4 over all points at once: state (P, 28); each step is a handful of array operations."""
    tb = system.tables(n_steps)
    omega = 2 * np.pi * freqs / system.teeth_pinion
    dt = (1.0 / (freqs * n_steps))[:, None]
    k_mat, c_mat, g1 = system.stiffness, system.damping, system.gyroscopic_unit
    b, load, minv = system.backlash, system.load, system.minv
    y = np.tile(system.static_state, (freqs.size, 1))

    def rhs(y: np.ndarray, row: int) -> np.ndarray:
        q, v = y[:, :14], y[:, 14:]
        acc = load - q @ k_mat.T - v @ c_mat.T - omega[:, None] * (v @ g1.T)
        h = tb.h[row]                                             # (n_if, 14)
        x = q @ h.T - tb.te[row]                                  # (P, n_if)
        xd = v @ h.T - omega[:, None] * tb.te_slope[row]
        k, c = tb.stiffness[row], tb.damping[row]
        f = contact_force_array(x, xd, k, c, b, True)            # the kernel's contact law
        acc -= f @ h
        return np.concatenate([v, acc * minv], axis=1)

    rows = 2 * n_steps
    for _ in range(cycles):
        for i in range(n_steps):
            r0, r1, r2 = 2 * i, 2 * i + 1, (2 * i + 2) % rows
            k1 = rhs(y, r0)
            k2 = rhs(y + 0.5 * dt * k1, r1)
            k3 = rhs(y + 0.5 * dt * k2, r1)
            k4 = rhs(y + dt * k3, r2)
            y = y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def numba_points(system: NltvSystem, freqs: np.ndarray, n_steps: int, cycles: int,
                 workers: int) -> np.ndarray:
    n_if = system.tables(n_steps).n_interfaces

    def one(f: float) -> np.ndarray:
        inputs = kernel_inputs(system, f, n_steps, gate_damping=True)
        p = integrate_cycles(system.static_state.copy(), cycles, inputs,
                             cycles, np.empty((0, 28)), np.empty((0, n_if)))
        return np.asarray(p[-1])

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return np.array(list(pool.map(one, freqs)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=200)
    parser.add_argument("--cycles", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    design = reference_design()
    table = synthesize(generate_ltca(design, [design.operating.pinion_torque]), design)
    system = build_nltv_system(design, table)
    freqs = np.linspace(1000.0, 5000.0, args.points)      # one step count for every point
    n_steps = system.steps_per_cycle(float(freqs[0]), NltvOptions())
    work = args.points * args.cycles * n_steps
    numba_points(system, freqs[:2], n_steps, 1, 1)          # compile
    results = {}
    for name, run in (("numba, 1 thread", lambda: numba_points(system, freqs, n_steps,
                                                               args.cycles, 1)),
                      (f"numba, {os.cpu_count()} threads",
                       lambda: numba_points(system, freqs, n_steps, args.cycles,
                                            os.cpu_count() or 1)),
                      ("numpy batched", lambda: numpy_batched(system, freqs, n_steps,
                                                              args.cycles))):
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            out = run()
            times.append(time.perf_counter() - t0)
        results[name] = (float(np.median(times)), out)
    ref = results["numba, 1 thread"][1]
    print(f"{args.points} points × {args.cycles} cycles × {n_steps} steps = {work} point-steps")
    for name, (t, out) in results.items():
        diff = np.max(np.abs(out - ref)) / np.max(np.abs(ref))
        print(f"{name:>18}: {t:7.3f} s median, {t / work * 1e9:8.1f} ns per point-step, "
              f"max relative state difference {diff:.1e}")
    base = results["numpy batched"][0]
    for name, (t, _) in results.items():
        print(f"numpy batched / {name}: {base / t:6.1f}×")


if __name__ == "__main__":
    main()
