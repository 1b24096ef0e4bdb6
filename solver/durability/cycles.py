"""Rainflow cycle counting of load histories (ASTM E1049-85 §5.4.4), with a pinned convention.

Counting is done with the ``rainflow`` package (MIT, exact: no quantisation into load classes),
3-point range test. Two conventions for the *residue* (the ranges left open at the end):

``"half"`` (default)
    ASTM E1049-85 as written and as ``rainflow.extract_cycles`` does it: every range that
    contains the starting point, and every range left on the stack at the end, counts as one
    half cycle (count 0.5).
``"periodic"``
    The history is one period of a repeating block (ASTM E1049-85 §5.4.4: start a repeating
    history at its highest peak). The reversals are rotated to start and end at the highest
    peak, the joint between the last and the first sample included, so every range closes
    (the half cycles come in equal pairs). This is the right count for a block that repeats
    to failure. ``fatpack.find_rainflow_ranges`` "closes the residue" by counting it
    concatenated with itself; that agrees with ``"periodic"`` when the first and last samples
    are reversals of the repeated history (test vector T2, docs/durability.md §10), not always
    otherwise (fatpack keeps them as reversals at the joint).

Per-tooth histories are pulse trains: one engagement (mesh pass) per revolution of the tooth's
gear, zero force between passes (docs/durability.md §2). A pass that starts and ends at zero force,
its minimum, closes on itself: counting a train of passes gives the union of the passes' own
counts, the two conventions agree, and each pass gives exactly one cycle with valley 0 and
range = the pass's peak force, plus the sub-cycles of its dynamic ripple.

A cycle is stored as its valley and peak (the two reversals it joins) and its count, so a
monotone increasing map of the load (σ_F = c_F F, σ_H = c_H √F) maps the cycles one to one: the
3-point test compares two values of the same kind (two peaks or two valleys), an order such a
map keeps (:meth:`CycleSpectrum.mapped`).

Examples
--------
>>> import numpy as np
>>> s = count_cycles(np.array([-2.0, 1, -3, 5, -1, 3, -4, 4, -2]))
>>> [(float(r), float(n)) for r, n in s.range_counts()]
[(3.0, 0.5), (4.0, 1.5), (6.0, 0.5), (8.0, 1.0), (9.0, 0.5)]
>>> p = count_cycles(np.array([-2.0, 1, -3, 5, -1, 3, -4, 4, -2]), residue="periodic")
>>> [(float(r), float(n)) for r, n in p.range_counts()]
[(3.0, 1.0), (4.0, 1.0), (7.0, 1.0), (9.0, 1.0)]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import rainflow  # type: ignore[import-untyped]

from solver.errors import SolverInputError
from solver.vocabulary import RESIDUE_MODES, ResidueMode

FloatArray = npt.NDArray[np.float64]



def _frozen(values: npt.ArrayLike) -> FloatArray:
    out = np.array(values, dtype=np.float64, copy=True).reshape(-1)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class CycleSpectrum:
    """Counted load cycles: valley, peak and count of each, n cycles, in one load unit.

    The unit is the history's (N for a force, Pa for a stress); ``unit`` names it.

    Attributes
    ----------
    valley : ndarray, shape (n,)
        Lower reversal of each cycle.
    peak : ndarray, shape (n,)
        Upper reversal of each cycle (≥ ``valley``).
    count : ndarray, shape (n,)
        Cycles of each entry: 1 (full), 0.5 (half), or any non-negative number after scaling
        (passes per block, repeats).
    unit : str
        Unit of ``valley`` and ``peak``.
    residue : {"half", "periodic"}
        The residue convention the cycles were counted with.
    """

    valley: FloatArray
    peak: FloatArray
    count: FloatArray
    unit: str = "N"
    residue: ResidueMode = "half"

    def __post_init__(self) -> None:
        for name in ("valley", "peak", "count"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        n = self.valley.shape[0]
        if self.peak.shape[0] != n or self.count.shape[0] != n:
            raise SolverInputError(
                f"cycles: valley, peak and count must have one entry per cycle, got shapes "
                f"{self.valley.shape}, {self.peak.shape}, {self.count.shape}"
            )
        if np.any(self.peak < self.valley):
            raise SolverInputError("cycles.peak: must not be below cycles.valley")
        if np.any(~np.isfinite(self.count)) or np.any(self.count < 0.0):
            raise SolverInputError("cycles.count: must be finite and ≥ 0")

    @property
    def n_cycles(self) -> int:
        """Number of entries n (not the total count)."""
        return int(self.count.shape[0])

    @property
    def range(self) -> FloatArray:
        """peak − valley, shape (n,)."""
        out: FloatArray = self.peak - self.valley
        return out

    @property
    def mean(self) -> FloatArray:
        """(peak + valley) / 2, shape (n,)."""
        out: FloatArray = 0.5 * (self.peak + self.valley)
        return out

    @property
    def total_count(self) -> float:
        """Σ count."""
        return float(np.sum(self.count))

    def scaled(self, factor: float) -> CycleSpectrum:
        """The same cycles with every count times ``factor`` (≥ 0): passes, repeats."""
        if not (np.isfinite(factor) and factor >= 0.0):
            raise SolverInputError(f"factor: must be finite and ≥ 0, got {factor!r}")
        return CycleSpectrum(self.valley, self.peak, self.count * factor, self.unit, self.residue)

    def mapped(self, load_map: Callable[[FloatArray], FloatArray], unit: str) -> CycleSpectrum:
        """The cycles of the history g(y) for a monotone non-decreasing map g (e.g. F → σ).

        Exact: rainflow pairs reversals by comparing values of the same kind, an order such a
        map keeps, so the cycles of g(y) are g of the cycles of y.
        """
        return CycleSpectrum(
            load_map(self.valley), load_map(self.peak), self.count, unit, self.residue
        )

    def range_counts(self) -> list[tuple[float, float]]:
        """Counts summed over equal ranges, ascending: the ``rainflow.count_cycles`` form."""
        ranges, inverse = np.unique(self.range, return_inverse=True)
        counts = np.bincount(inverse, weights=self.count, minlength=ranges.size)
        return [(float(r), float(c)) for r, c in zip(ranges, counts, strict=True)]

    def histogram(self, edges: npt.ArrayLike) -> FloatArray:
        """Σ count per range bin [e_j, e_{j+1}) (last bin closed), shape (len(edges) − 1,)."""
        e = check_edges(edges, "edges")
        hist, _ = np.histogram(self.range, bins=e, weights=self.count)
        return np.asarray(hist, dtype=np.float64)


def check_edges(edges: npt.ArrayLike, name: str) -> FloatArray:
    """Bin edges as a float array; raises SolverInputError naming ``name`` unless there are ≥ 2
    finite, strictly increasing edges."""
    e = np.asarray(edges, dtype=np.float64).reshape(-1)
    if e.size < 2 or not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0.0):
        raise SolverInputError(f"{name}: need at least 2 finite, strictly increasing bin edges")
    return e


def concatenate(spectra: Sequence[CycleSpectrum], unit: str | None = None) -> CycleSpectrum:
    """All cycles of ``spectra`` in one spectrum (an empty one if there are none).

    Raises
    ------
    SolverInputError
        If the spectra have different units.
    """
    units = {s.unit for s in spectra}
    if len(units) > 1:
        raise SolverInputError(f"spectra: cannot combine cycles in different units {units}")
    residues = {s.residue for s in spectra}
    residue: ResidueMode = residues.pop() if len(residues) == 1 else "half"
    the_unit = unit if unit is not None else (units.pop() if units else "N")
    if not spectra:
        return CycleSpectrum(np.zeros(0), np.zeros(0), np.zeros(0), the_unit, residue)
    return CycleSpectrum(
        np.concatenate([s.valley for s in spectra]),
        np.concatenate([s.peak for s in spectra]),
        np.concatenate([s.count for s in spectra]),
        the_unit,
        residue,
    )


def check_history(history: npt.ArrayLike, name: str) -> FloatArray:
    """``history`` as a 1-D float array with at least 2 finite samples.

    Raises
    ------
    SolverInputError
        Naming ``name``, if the history is empty, too short, not 1-D or not finite.
    """
    y = np.asarray(history, dtype=np.float64)
    if y.ndim != 1:
        raise SolverInputError(f"{name}: must be a 1-D history, got shape {y.shape}")
    if y.size < 2:
        raise SolverInputError(f"{name}: the history is empty or has one sample ({y.size})")
    if not np.all(np.isfinite(y)):
        raise SolverInputError(f"{name}: has non-finite samples")
    return y


def _periodic_sequence(y: FloatArray) -> FloatArray:
    """The reversals of ``y`` rotated to start, and end again, at the highest peak."""
    val = np.array([v for _, v in rainflow.reversals(y.tolist())], dtype=np.float64)
    top = int(np.argmax(val))
    out: FloatArray = val[np.r_[np.arange(top, val.size), np.arange(0, top), top]]
    return out


def count_cycles(
    history: npt.ArrayLike, *, residue: ResidueMode = "half", unit: str = "N"
) -> CycleSpectrum:
    """Rainflow-count a load history (ASTM E1049-85 3-point method, ``rainflow`` package).

    Parameters
    ----------
    history : array_like, shape (n,)
        Load samples in time order (n ≥ 2), in ``unit``.
    residue : {"half", "periodic"}
        Residue convention (module docstring): ASTM half cycles, or the history as one period of
        a repeating block (all cycles closed).
    unit : str
        Unit of the history, carried into the result.

    Returns
    -------
    CycleSpectrum
        One entry per counted cycle or half cycle; ranges of zero are dropped.

    Raises
    ------
    SolverInputError
        If the history is empty, shorter than 2 samples, not 1-D or not finite, or ``residue``
        is unknown.
    """
    y = check_history(history, "history")
    if residue not in RESIDUE_MODES:
        raise SolverInputError(f"residue: must be one of {list(RESIDUE_MODES)}, got {residue!r}")
    seq = _periodic_sequence(y) if residue == "periodic" else y
    cycles = list(rainflow.extract_cycles(seq.tolist()))
    if not cycles:
        return CycleSpectrum(np.zeros(0), np.zeros(0), np.zeros(0), unit, residue)
    i1 = np.array([c[3] for c in cycles], dtype=np.int64)
    i2 = np.array([c[4] for c in cycles], dtype=np.int64)
    count = np.array([c[2] for c in cycles], dtype=np.float64)
    a, b = seq[i1], seq[i2]
    keep = a != b
    return CycleSpectrum(np.minimum(a, b)[keep], np.maximum(a, b)[keep], count[keep], unit, residue)


def count_pass_train(
    passes: Sequence[npt.ArrayLike], *, residue: ResidueMode = "half", unit: str = "N"
) -> CycleSpectrum:
    """Rainflow-count a train of mesh passes of one tooth, concatenated in the given order.

    Parameters
    ----------
    passes : sequence of array_like, each shape (n_k,)
        The tooth's force history over each pass, in ``unit``; for per-tooth histories each
        starts and ends at zero force (the samples before entry and after exit).
    residue : {"half", "periodic"}
    unit : str

    Returns
    -------
    CycleSpectrum
        For passes that start and end at their minimum, zero: exactly one cycle per pass with
        range = the pass's peak, plus its ripple sub-cycles (docs/durability.md §2, test vector T3).

    Raises
    ------
    SolverInputError
        If there are no passes or a pass is empty (naming ``passes[k]``).
    """
    if len(passes) == 0:
        raise SolverInputError("passes: need at least one mesh pass")
    arrays = [check_history(p, f"passes[{k}]") for k, p in enumerate(passes)]
    return count_cycles(np.concatenate(arrays), residue=residue, unit=unit)
