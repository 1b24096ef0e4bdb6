"""Frequency sweeps of the NLTV response.

Two modes (docs/formulation.md §5.3):

* ``independent``: every point starts from the static equilibrium; the points run as one batch
  on a thread pool (the compiled kernels release the GIL).
* ``continuation``: each point starts from the previous point's final state, sweeping ``up``,
  ``down`` or ``both`` (the two directions run in parallel). A softening backlash nonlinearity
  keeps the separated, high-amplitude branch alive on the way down: where the up and down
  sweeps disagree is the multi-solution (hysteresis) band, and the large changes between
  neighbouring points of one sweep are its jumps.

The amplitude compared between sweeps is the RMS of the translational DTE fluctuation.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.errors import SolverInputError
from solver.nltv.steady import SteadyState, solve_point
from solver.nltv.system import NltvOptions, NltvSystem
from solver.vocabulary import SweepDirection, SweepMode

FloatArray = npt.NDArray[np.float64]
#: Sweep words (the vocabulary's), under the short names this module's API uses.
Direction = SweepDirection
Mode = SweepMode
Progress = Callable[[int, int], None]

#: Neighbouring points whose DTE RMS differ by more than this factor mark a jump.
JUMP_RATIO = 1.5
#: Up and down sweeps that differ by more than this (relative) are in the hysteresis band.
HYSTERESIS_TOLERANCE = 0.01


def dte_rms(system: NltvSystem, steady: SteadyState) -> float:
    """RMS of the translational DTE fluctuation h_refᵀ q − mean over the recorded cycles, m."""
    dte = steady.state[:, :14] @ system.h_reference
    return float(np.sqrt(np.mean((dte - dte.mean()) ** 2)))


@dataclass(frozen=True, eq=False)
class Jump:
    """A jump between two neighbouring points of one continuation sweep."""

    direction: str
    from_hz: float
    to_hz: float
    ratio: float


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Steady states of a frequency sweep.

    Attributes
    ----------
    mode : {"independent", "continuation"}
    mesh_frequencies_hz : shape (n,), Hz, ascending
    sweeps : dict[str, tuple[SteadyState, ...]]
        ``"independent"``, or ``"up"`` and/or ``"down"``; each in ascending frequency.
    dte_rms : dict[str, ndarray shape (n,)], m — the compared amplitude per sweep
    jumps : tuple[Jump, ...]
    hysteresis_hz : tuple[tuple[float, float], ...]
        Frequency intervals where the up and down sweeps differ by more than
        ``HYSTERESIS_TOLERANCE`` (empty unless both directions ran).
    """

    mode: str
    mesh_frequencies_hz: FloatArray
    sweeps: dict[str, tuple[SteadyState, ...]]
    dte_rms: dict[str, FloatArray]
    jumps: tuple[Jump, ...]
    hysteresis_hz: tuple[tuple[float, float], ...]


def _frequencies(mesh_frequencies_hz: Sequence[float] | FloatArray) -> FloatArray:
    f = np.asarray(mesh_frequencies_hz, dtype=np.float64)
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise SolverInputError("mesh_frequencies_hz must be a non-empty 1-D array of positive Hz")
    if np.any(np.diff(f) <= 0):
        raise SolverInputError("mesh_frequencies_hz must be strictly ascending")
    return f


def _independent(
    system: NltvSystem, f: FloatArray, options: NltvOptions, workers: int, progress: Progress | None
) -> tuple[SteadyState, ...]:
    done = 0

    def one(freq: float) -> SteadyState:
        nonlocal done
        result = solve_point(system, freq, options)
        done += 1
        if progress is not None:
            progress(done, f.size)
        return result

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return tuple(pool.map(one, f))


def _continue(
    system: NltvSystem, f: FloatArray, options: NltvOptions, step: Callable[[], None]
) -> tuple[SteadyState, ...]:
    out: list[SteadyState] = []
    y: FloatArray | None = None
    for freq in f:
        s = solve_point(system, float(freq), options, y0=y)
        y = s.final_state
        out.append(s)
        step()
    return tuple(out)


def _jumps(name: str, f: FloatArray, amp: FloatArray) -> list[Jump]:
    ratio = np.maximum(amp[1:], 1e-300) / np.maximum(amp[:-1], 1e-300)
    big = np.flatnonzero((ratio > JUMP_RATIO) | (ratio < 1 / JUMP_RATIO))
    order = big if name != "down" else big[::-1]
    return [
        Jump(
            name,
            *((float(f[i]), float(f[i + 1])) if name != "down" else (float(f[i + 1]), float(f[i]))),
            float(ratio[i] if name != "down" else 1 / ratio[i]),
        )
        for i in order
    ]


def _bands(f: FloatArray, mask: npt.NDArray[np.bool_]) -> tuple[tuple[float, float], ...]:
    bands, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if start is not None and (not m or i == mask.size - 1):
            end = i if m else i - 1
            bands.append((float(f[start]), float(f[end])))
            start = None
    return tuple(bands)


def sweep(
    system: NltvSystem,
    mesh_frequencies_hz: Sequence[float] | FloatArray,
    *,
    mode: Mode = "independent",
    direction: Direction = "both",
    options: NltvOptions | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
) -> SweepResult:
    """Steady-state NLTV response over a list of mesh frequencies.

    Parameters
    ----------
    system : NltvSystem
    mesh_frequencies_hz : array_like, shape (n,), Hz, strictly ascending
    mode : {"independent", "continuation"}
    direction : {"up", "down", "both"}
        Continuation only.
    options : NltvOptions, optional
    workers : int, optional
        Threads for independent points (default: the CPU count).
    progress : callable(done, total), optional
        Called after every point (from worker threads in independent mode).
    """
    f = _frequencies(mesh_frequencies_hz)
    opts = options or NltvOptions()
    if mode not in ("independent", "continuation"):
        raise SolverInputError(f"mode must be 'independent' or 'continuation', not {mode!r}")
    if direction not in ("up", "down", "both"):
        raise SolverInputError(f"direction must be 'up', 'down' or 'both', not {direction!r}")
    n_workers = workers or os.cpu_count() or 1
    sweeps: dict[str, tuple[SteadyState, ...]] = {}
    if mode == "independent":
        sweeps["independent"] = _independent(system, f, opts, n_workers, progress)
    else:
        names = ["up", "down"] if direction == "both" else [direction]
        total, done = f.size * len(names), 0

        def step() -> None:
            nonlocal done
            done += 1
            if progress is not None:
                progress(done, total)

        def run(name: str) -> tuple[SteadyState, ...]:
            if name == "up":
                return _continue(system, f, opts, step)
            return tuple(reversed(_continue(system, f[::-1], opts, step)))

        with ThreadPoolExecutor(max_workers=min(n_workers, len(names))) as pool:
            for name, result in zip(names, pool.map(run, names), strict=True):
                sweeps[name] = result
    amps = {k: np.array([dte_rms(system, s) for s in v]) for k, v in sweeps.items()}
    jumps, bands = jumps_and_bands(f, amps, continuation=mode == "continuation")
    return SweepResult(
        mode=mode,
        mesh_frequencies_hz=f,
        sweeps=sweeps,
        dte_rms=amps,
        jumps=jumps,
        hysteresis_hz=bands,
    )


def jumps_and_bands(
    mesh_frequencies_hz: FloatArray, amplitudes: Mapping[str, FloatArray], *, continuation: bool
) -> tuple[tuple[Jump, ...], tuple[tuple[float, float], ...]]:
    """Jumps and hysteresis bands of a sweep from its compared amplitudes.

    Parameters
    ----------
    mesh_frequencies_hz : shape (n,), Hz, ascending
    amplitudes : dict[str, ndarray shape (n,)]
        Per sweep (``"independent"``, ``"up"``, ``"down"``) the compared amplitude in
        ascending frequency (the DTE RMS, m, as :func:`sweep` uses).
    continuation : bool
        Jumps are looked for only along continuation sweeps (an amplitude ratio beyond
        ``JUMP_RATIO`` between neighbours, in the sweep's own direction).

    Returns
    -------
    jumps, hysteresis_hz
        As in :class:`SweepResult`; bands only where both ``"up"`` and ``"down"`` are given.
    """
    f = np.asarray(mesh_frequencies_hz, dtype=np.float64)
    jumps: list[Jump] = []
    if continuation:
        for name, amp in amplitudes.items():
            jumps += _jumps(name, f, np.asarray(amp, dtype=np.float64))
    bands: tuple[tuple[float, float], ...] = ()
    if "up" in amplitudes and "down" in amplitudes:
        up = np.asarray(amplitudes["up"], dtype=np.float64)
        down = np.asarray(amplitudes["down"], dtype=np.float64)
        diff = np.abs(up - down) / np.maximum(np.maximum(up, down), 1e-300)
        bands = _bands(f, diff > HYSTERESIS_TOLERANCE)
    return tuple(jumps), bands
