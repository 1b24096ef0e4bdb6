"""The force on one physical tooth pair over its whole engagement (seed Figures 7, 11–13).

The NLTV model carries its mesh forces on *slots*: interface s (label ``pairs[s]``) holds the
physical tooth pair ``pairs[s] + m`` during the m-th mesh cycle after the recording start (the
recording starts at the tables' first roll angle φ_0, see
:func:`solver.mesh_params.physical_pairs`). So physical pair P sits in the slot labelled P − m
during cycle m, and moves from the entering slot (largest label) to the leaving one (smallest
label) through its engagement. Its history is the
slot forces stitched along that path: F_P(t_i) = F_{s(P − m_i)}(t_i), zero while no slot holds it.

This is what fatigue and wear studies consume (docs/durability.md): the raw F_P(t) and its dynamic
increment over the quasi-static LTCA share at the same roll angle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.errors import SolverInputError
from solver.nltv.outputs import recording_tables, unwrapped_roll
from solver.nltv.steady import SteadyState
from solver.nltv.system import NltvSystem
from solver.nltv.tables import MeshTimeTables

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Label of :attr:`ToothForceHistory.slot` at samples where no slot holds the pair.
NO_SLOT = np.iinfo(np.int64).min


@dataclass(frozen=True, eq=False)
class ToothForceHistory:
    """The mesh force on one physical tooth pair through one engagement.

    The samples run from the last sample before the pair enters contact to the first sample
    after it leaves (both outside its contact window, force 0), n of them, at the recording's
    step starts.

    Attributes
    ----------
    pair : int
        Physical pair label P: slot label plus recorded cycle
        (:func:`solver.mesh_params.physical_pairs`).
    mesh_frequency_hz : float, Hz
    time : ndarray, shape (n,), s
        From the start of the recording.
    roll_angle : ndarray, shape (n,), rad
        Pinion roll ψ = φ − φ_in relative to the pair's first engaged sample (ψ = 0 there, the
        first sample is at ψ < 0).
    force : ndarray, shape (n,), N
        F_P(t), the integrated force of the slot holding the pair (0 where none does).
    quasi_static_force : ndarray, shape (n,), N
        F_P^qs(φ), the quasi-static (LTCA) share at the same roll angle.
    dynamic_increment : ndarray, shape (n,), N
        ΔF_P = F_P − F_P^qs.
    stiffness : ndarray, shape (n,), N/m
        k_P(φ), the pair's mesh stiffness (> 0 inside the contact window).
    slot : ndarray of int, shape (n,)
        Label of the slot holding the pair at each sample (``NO_SLOT`` where none does).
    sample_index : ndarray of int, shape (n,)
        Index of each sample into the recording (``SteadyState.time`` and friends).
    engagement_cycles : float
        Duration in mesh cycles of the engagement (samples with k_P > 0, times 1/steps per
        cycle): the pair's share of the contact ratio.
    steps_per_cycle : int
    """

    pair: int
    mesh_frequency_hz: float
    time: FloatArray
    roll_angle: FloatArray
    force: FloatArray
    quasi_static_force: FloatArray
    dynamic_increment: FloatArray
    stiffness: FloatArray
    slot: IntArray
    sample_index: IntArray
    engagement_cycles: float
    steps_per_cycle: int

    def __post_init__(self) -> None:
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    @property
    def peak_force(self) -> float:
        """max_t F_P, N."""
        return float(np.max(self.force))

    @property
    def peak_quasi_static_force(self) -> float:
        """max_t F_P^qs, N."""
        return float(np.max(self.quasi_static_force))


@dataclass(frozen=True)
class _Engagement:
    """Where the pairs' engagements fall in the recording.

    A pair P enters at global sample (P − hi) n_s + first and leaves at (P − lo) n_s + last
    (``hi``/``lo`` the largest/smallest label of an engaged slot, ``first``/``last`` the first
    engaged step of slot ``hi`` and the last of slot ``lo``).
    """

    labels: IntArray
    hi: int
    lo: int
    first: int
    last: int
    n_steps: int
    n_samples: int

    def entry(self, pair: int) -> int:
        return (pair - self.hi) * self.n_steps + self.first

    def exit(self, pair: int) -> int:
        return (pair - self.lo) * self.n_steps + self.last

    @property
    def first_pair(self) -> int:
        """Smallest P whose entry has a sample before it: entry(P) ≥ 1."""
        return self.hi + int(np.ceil((1 - self.first) / self.n_steps))

    def inside(self, pair: int) -> bool:
        return self.entry(pair) >= 1 and self.exit(pair) <= self.n_samples - 2

    def cycles_needed(self, pair: int) -> int:
        """Recorded cycles for pair ``pair``'s engagement and its two bracketing samples."""
        return int(np.ceil((self.exit(pair) + 2) / self.n_steps))


def _engagement(system: NltvSystem, steady: SteadyState) -> tuple[MeshTimeTables, _Engagement]:
    tables = recording_tables(system, steady)
    if system.kind != "multi":
        raise SolverInputError(
            f"system: tooth-pair histories need a multi-point mesh (one slot per tooth pair), "
            f"this system's mesh is {system.kind!r}"
        )
    n_steps = int(steady.steps_per_cycle)
    engaged = tables.stiffness[0::2] > 0.0  # (n_steps, n_if), the recorded rows of one cycle
    labels = np.asarray(tables.pairs, dtype=np.int64)
    used = np.flatnonzero(engaged.any(axis=0))
    if used.size == 0:
        raise SolverInputError("system: no slot of the mesh tables is ever in contact")
    hi = int(used[np.argmax(labels[used])])
    lo = int(used[np.argmin(labels[used])])
    return tables, _Engagement(
        labels=labels,
        hi=int(labels[hi]),
        lo=int(labels[lo]),
        first=int(np.flatnonzero(engaged[:, hi])[0]),
        last=int(np.flatnonzero(engaged[:, lo])[-1]),
        n_steps=n_steps,
        n_samples=int(steady.state.shape[0]),
    )


def _history(
    tables: MeshTimeTables, steady: SteadyState, eng: _Engagement, pair: int
) -> ToothForceHistory:
    start, stop = eng.entry(pair) - 1, eng.exit(pair) + 2
    idx = np.arange(start, stop, dtype=np.int64)
    roll, cycle = unwrapped_roll(tables, steady)
    label = pair - cycle[idx]
    # slot index of each label, or −1 where no slot holds the pair
    order = np.argsort(eng.labels)
    pos = np.searchsorted(eng.labels[order], label)
    pos = np.minimum(pos, eng.labels.shape[0] - 1)
    slot = np.where(eng.labels[order][pos] == label, order[pos], -1)
    held = slot >= 0
    rows = steady.roll_rows[idx]
    col = np.maximum(slot, 0)

    def pick(values: FloatArray, at: IntArray) -> FloatArray:
        return np.asarray(np.where(held, values[at, col], 0.0), dtype=np.float64)

    force = pick(steady.force, idx)
    qs = pick(tables.quasi_static_force, rows)
    k = pick(tables.stiffness, rows)
    entry = eng.entry(pair)
    return ToothForceHistory(
        pair=int(pair),
        mesh_frequency_hz=float(steady.mesh_frequency_hz),
        time=np.array(steady.time[idx], dtype=np.float64),
        roll_angle=np.asarray(roll[idx] - roll[entry], dtype=np.float64),
        force=force,
        quasi_static_force=qs,
        dynamic_increment=force - qs,
        stiffness=k,
        slot=np.where(held, label, NO_SLOT).astype(np.int64),
        sample_index=idx,
        engagement_cycles=float(np.count_nonzero(k > 0.0) / eng.n_steps),
        steps_per_cycle=eng.n_steps,
    )


def _too_short(eng: _Engagement, pair: int, what: str) -> SolverInputError:
    recorded = eng.n_samples // eng.n_steps
    return SolverInputError(
        f"steady: {what} needs at least {eng.cycles_needed(pair)} recorded mesh cycles (an "
        f"engagement spans slots {eng.hi} … {eng.lo}, {eng.hi - eng.lo + 1} slot labels), the "
        f"recording has {recorded}; raise NltvOptions.record_cycles"
    )


def tooth_force_history(
    system: NltvSystem, steady: SteadyState, pair: int | None = None
) -> ToothForceHistory:
    """The force on one physical tooth pair over its whole engagement.

    Parameters
    ----------
    system : NltvSystem
        A multi-point system (one slot interface per tooth pair).
    steady : SteadyState
        Returned by :func:`solver.nltv.steady.solve_point` for ``system``.
    pair : int, optional
        Physical pair label P; default the first pair whose whole engagement (with one sample
        before its entry and one after its exit) lies inside the recording.

    Returns
    -------
    ToothForceHistory

    Raises
    ------
    SolverInputError
        If the system is not multi-point, no slot is ever in contact, the recording is too short
        to hold a whole engagement (the message gives the cycles needed: about the number of
        slot labels, plus one when the engagement touches a cycle boundary), or ``pair``'s
        engagement is not inside the recording (the message gives the pairs that are).
    """
    tables, eng = _engagement(system, steady)
    first = eng.first_pair
    if pair is None:
        if not eng.inside(first):
            raise _too_short(eng, first, "a whole tooth-pair engagement")
        return _history(tables, steady, eng, first)
    if isinstance(pair, bool) or not isinstance(pair, int | np.integer):
        raise SolverInputError(f"pair: must be an integer label, got {pair!r}")
    if not eng.inside(int(pair)):
        last = first
        while eng.inside(last + 1):
            last += 1
        inside = f"pairs {first} … {last}" if eng.inside(first) else "no pair"
        raise SolverInputError(
            f"pair: the engagement of pair {pair} is not inside the recording "
            f"({inside} are; samples {eng.entry(int(pair)) - 1} … {eng.exit(int(pair)) + 1} "
            f"needed, 0 … {eng.n_samples - 1} recorded)"
        )
    return _history(tables, steady, eng, int(pair))


def all_tooth_histories(system: NltvSystem, steady: SteadyState) -> tuple[ToothForceHistory, ...]:
    """The distinct tooth-pair histories of the recording.

    In a period-n response pair P and pair P + n see the same history (the mesh tables repeat
    every cycle, the response every n cycles), so there are n distinct ones: one per residue
    class of P mod n, the first n pairs whose engagements lie inside the recording. Without a
    period (status ``"non_periodic"`` or ``"max_cycles"``) every pair whose engagement lies inside
    the recording is returned.

    Parameters
    ----------
    system : NltvSystem
        A multi-point system.
    steady : SteadyState

    Returns
    -------
    tuple of ToothForceHistory
        In ascending pair label.

    Raises
    ------
    SolverInputError
        As :func:`tooth_force_history`, or if the recording cannot hold ``period`` consecutive
        engagements.
    """
    tables, eng = _engagement(system, steady)
    first = eng.first_pair
    period = int(steady.period)
    if period >= 1:
        last = first + period - 1
        if not eng.inside(last):
            raise _too_short(eng, last, f"{period} distinct engagements (period {period})")
    else:
        if not eng.inside(first):
            raise _too_short(eng, first, "a whole tooth-pair engagement")
        last = first
        while eng.inside(last + 1):
            last += 1
    return tuple(_history(tables, steady, eng, p) for p in range(first, last + 1))
