"""Duty cycles, per-tooth cycle spectra and load duration / revolution distributions.

A duty cycle (a *block*, repeated to failure) is a list of operating points, each with a pinion
torque T_i (N·m, signed: drive > 0, coast < 0), a pinion speed n_i (rpm), a duration t_i (s) and
the per-tooth force over one mesh pass at that point. Per-tooth cycles (docs/durability.md §3):

* a pinion tooth makes one mesh pass per pinion revolution, n_i t_i / 60 passes at point i;
* a ring-gear tooth one per gear revolution, n_i t_i / (60 u), u = z_g / z_p: 1/u as many.

Each pass's cycles are counted once (:func:`~solver.durability.cycles.count_cycles`) and scaled
by the passes. Because a pass starts and ends at zero force, this equals counting the whole
train of passes (docs/durability.md §2), and there are no cycles across points.

Distinct tooth histories. In a period-m steady state physical pair P and P + m see the same
force history, so a point holds m distinct pass histories, one per class c = P mod m (in pair
order, first class c = 0). Pinion tooth j meets the pairs P ≡ j (mod z_p), so over many
revolutions it sees the classes c ≡ j (mod gcd(z_p, m)), each equally often; ring-gear tooth j
likewise with z_g. With m = 1 every tooth sees the same history.

Flanks. Drive contact forces are ≥ 0 and back-side (coast-flank) forces ≤ 0 in the NLTV
results; the drive-flank history is max(F, 0) and the coast-flank history max(−F, 0). A duty
point with a negative torque uses the simulated (drive) history scaled by the caller, with the
flanks swapped: the mirrored approximation of the NLTV coast model.

Examples
--------
>>> d = load_distribution([200.0], [3000.0], [10.0], [100.0, 300.0], ratio=3.727)
>>> float(d.duration[0]), float(d.pinion_revolutions[0]), round(float(d.gear_revolutions[0]), 1)
(10.0, 500.0, 134.2)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.durability.cycles import (
    CycleSpectrum,
    check_edges,
    check_history,
    concatenate,
    count_cycles,
)
from solver.errors import SolverInputError
from solver.readonly import readonly
from solver.vocabulary import FLANKS, MEMBERS, Flank, Member, ResidueMode

FloatArray = npt.NDArray[np.float64]


def _finite(value: float, name: str, *, minimum: float | None = None, strict: bool = False) -> None:
    ok = isinstance(value, int | float) and math.isfinite(value)
    if ok and minimum is not None:
        ok = value > minimum if strict else value >= minimum
    if not ok:
        rule = "" if minimum is None else (f" > {minimum:g}" if strict else f" ≥ {minimum:g}")
        raise SolverInputError(f"{name}: must be a finite number{rule}, got {value!r}")


Histories = npt.ArrayLike | Sequence[npt.ArrayLike]


def as_histories(value: Histories) -> tuple[npt.ArrayLike, ...]:
    """One pass history (a 1-D array or a list of numbers) or a sequence of them, as a tuple."""
    if isinstance(value, np.ndarray):
        return (value,) if value.ndim == 1 else tuple(value)
    items = list(value) if isinstance(value, Sequence) else [value]
    if items and all(isinstance(v, int | float) for v in items):
        return (np.asarray(items, dtype=np.float64),)
    return tuple(items)


@dataclass(frozen=True, eq=False)
class DutyPoint:
    """One operating point of a duty cycle.

    Attributes
    ----------
    pinion_torque : float, N·m
        Signed: drive > 0, coast < 0 (selects which flank the history loads).
    pinion_speed_rpm : float, rpm
        > 0.
    duration : float, s
        Time at this point per block, ≥ 0.
    pass_forces : tuple of ndarray, each shape (n_k,), N
        The per-tooth force over one mesh pass, one history per distinct pair class (module
        docstring; one history for a period-1 response), already at this point's torque.
        Each needs ≥ 2 finite samples; a peak force alone can be given as ``[0, F, 0]``.
    label : str
        Provenance: which result the histories come from.
    """

    pinion_torque: float
    pinion_speed_rpm: float
    duration: float
    pass_forces: tuple[FloatArray, ...]
    label: str = ""

    def __post_init__(self) -> None:
        _finite(self.pinion_torque, "pinion_torque")
        _finite(self.pinion_speed_rpm, "pinion_speed_rpm", minimum=0.0, strict=True)
        _finite(self.duration, "duration", minimum=0.0)
        raw = as_histories(self.pass_forces)
        if not raw:
            raise SolverInputError("pass_forces: need at least one pass history")
        arrays = tuple(readonly(check_history(f, f"pass_forces[{k}]")) for k, f in enumerate(raw))
        object.__setattr__(self, "pass_forces", arrays)

    @property
    def period(self) -> int:
        """Number m of distinct pass histories (pair classes)."""
        return len(self.pass_forces)

    def pinion_revolutions(self) -> float:
        """n t / 60, pinion revolutions (= passes of each pinion tooth) at this point."""
        return self.pinion_speed_rpm * self.duration / 60.0


@dataclass(frozen=True, eq=False)
class DutyCycle:
    """A block of operating points, repeated to failure.

    Attributes
    ----------
    points : tuple of DutyPoint
    """

    points: tuple[DutyPoint, ...]

    def __post_init__(self) -> None:
        pts = tuple(self.points)
        if not pts:
            raise SolverInputError("duty.points: need at least one operating point")
        for k, p in enumerate(pts):
            if not isinstance(p, DutyPoint):
                raise SolverInputError(f"duty.points[{k}]: must be a DutyPoint")
        object.__setattr__(self, "points", pts)

    @property
    def duration(self) -> float:
        """Block duration Σ t_i, s."""
        return float(sum(p.duration for p in self.points))

    def scaled_time(self, factor: float) -> DutyCycle:
        """The same block with every duration times ``factor`` (≥ 0)."""
        _finite(factor, "factor", minimum=0.0)
        return DutyCycle(
            tuple(
                DutyPoint(
                    p.pinion_torque, p.pinion_speed_rpm, p.duration * factor, p.pass_forces, p.label
                )
                for p in self.points
            )
        )


def duty_from_time_shares(
    torques: Sequence[float],
    speeds_rpm: Sequence[float],
    time_shares: Sequence[float],
    pass_forces: Sequence[Histories],
    block_duration: float,
    labels: Sequence[str] | None = None,
) -> DutyCycle:
    """A duty cycle from time shares α_i of a block of given duration (t_i = α_i T_block / Σα).

    Parameters
    ----------
    torques : sequence of float, N·m
    speeds_rpm : sequence of float, rpm
    time_shares : sequence of float
        α_i ≥ 0, not all zero; normalised by their sum.
    pass_forces : sequence
        Per point, one pass history (array, N) or a sequence of them (one per pair class).
    block_duration : float, s
        > 0.
    labels : sequence of str, optional

    Returns
    -------
    DutyCycle

    Raises
    ------
    SolverInputError
        Naming ``time_share[i]`` (negative or non-finite), ``time_shares`` (all zero or a
        length that does not match) or ``block_duration``.
    """
    n = len(torques)
    if not (len(speeds_rpm) == len(time_shares) == len(pass_forces) == n) or n == 0:
        raise SolverInputError(
            "time_shares: torques, speeds_rpm, time_shares and pass_forces need one entry per "
            f"point, got {n}, {len(speeds_rpm)}, {len(time_shares)}, {len(pass_forces)}"
        )
    for i, a in enumerate(time_shares):
        _finite(a, f"time_share[{i}]", minimum=0.0)
    _finite(block_duration, "block_duration", minimum=0.0, strict=True)
    total = float(sum(time_shares))
    if total <= 0.0:
        raise SolverInputError("time_shares: at least one share must be > 0")
    names = list(labels) if labels is not None else [""] * n
    points = []
    for i in range(n):
        points.append(
            DutyPoint(
                torques[i],
                speeds_rpm[i],
                block_duration * time_shares[i] / total,
                tuple(np.asarray(h, dtype=np.float64) for h in as_histories(pass_forces[i])),
                names[i],
            )
        )
    return DutyCycle(tuple(points))


def passes_per_block(point: DutyPoint, member: Member, ratio: float) -> float:
    """Mesh passes of one tooth of ``member`` at ``point`` per block (ratio u = z_g/z_p)."""
    revs = point.pinion_revolutions()
    return revs if member == "pinion" else revs / ratio


def flank_force(force: npt.ArrayLike, flank: Flank, torque_sign: float = 1.0) -> FloatArray:
    """The part of a signed tooth-force history that loads ``flank``, N (≥ 0).

    Drive flank max(F, 0), coast flank max(−F, 0); a negative ``torque_sign`` swaps them.
    """
    f = np.asarray(force, dtype=np.float64)
    loads_drive = (flank == "drive") == (torque_sign >= 0.0)
    out: FloatArray = np.maximum(f, 0.0) if loads_drive else np.maximum(-f, 0.0)
    return out


@dataclass(frozen=True, eq=False)
class ToothSpectra:
    """Per-tooth force cycles of one member and flank over one block.

    Attributes
    ----------
    member : {"pinion", "gear"}
    flank : {"drive", "coast"}
    cycles : tuple of CycleSpectrum, length n_teeth, N
        Force cycles of tooth j per block (counts = cycles per pass × passes).
    passes : ndarray, shape (n_teeth,)
        Mesh passes of each tooth per block.
    peak_force : ndarray, shape (n_teeth,), N
        Largest flank force of each tooth over the block (0 if never loaded).
    block_duration : float, s
    residue : {"half", "periodic"}
    """

    member: Member
    flank: Flank
    cycles: tuple[CycleSpectrum, ...]
    passes: FloatArray
    peak_force: FloatArray
    block_duration: float
    residue: ResidueMode

    def __post_init__(self) -> None:
        object.__setattr__(self, "passes", readonly(self.passes))
        object.__setattr__(self, "peak_force", readonly(self.peak_force))

    @property
    def n_teeth(self) -> int:
        """Number of teeth of the member."""
        return len(self.cycles)


def classes_seen(tooth: int, n_teeth: int, period: int) -> list[int]:
    """Pair classes c (mod ``period``) that tooth ``tooth`` meets, each equally often."""
    d = math.gcd(n_teeth, period)
    return [c for c in range(period) if c % d == tooth % d]


def tooth_spectra(
    duty: DutyCycle,
    member: Member,
    flank: Flank,
    teeth_pinion: int,
    teeth_gear: int,
    *,
    residue: ResidueMode = "half",
) -> ToothSpectra:
    """Force cycles per tooth of ``member`` on ``flank`` over one block of ``duty``.

    Parameters
    ----------
    duty : DutyCycle
    member : {"pinion", "gear"}
    flank : {"drive", "coast"}
    teeth_pinion, teeth_gear : int
        z_p and z_g (u = z_g/z_p).
    residue : {"half", "periodic"}
        Counting convention of each pass (identical for passes that start and end at zero).

    Returns
    -------
    ToothSpectra

    Raises
    ------
    SolverInputError
        For an unknown member or flank, or tooth counts < 1.
    """
    if member not in MEMBERS:
        raise SolverInputError(f"member: must be one of {list(MEMBERS)}, got {member!r}")
    if flank not in FLANKS:
        raise SolverInputError(f"flank: must be one of {list(FLANKS)}, got {flank!r}")
    for name, z in (("teeth_pinion", teeth_pinion), ("teeth_gear", teeth_gear)):
        if not (isinstance(z, int) and z >= 1):
            raise SolverInputError(f"{name}: must be an integer ≥ 1, got {z!r}")
    ratio = teeth_gear / teeth_pinion
    n_teeth = teeth_pinion if member == "pinion" else teeth_gear
    per_tooth: list[list[CycleSpectrum]] = [[] for _ in range(n_teeth)]
    passes = np.zeros(n_teeth)
    peak = np.zeros(n_teeth)
    for point in duty.points:
        sign = 1.0 if point.pinion_torque >= 0.0 else -1.0
        flank_hist = [flank_force(f, flank, sign) for f in point.pass_forces]
        counted = [count_cycles(h, residue=residue) for h in flank_hist]
        n_pass = passes_per_block(point, member, ratio)
        for j in range(n_teeth):
            seen = classes_seen(j, n_teeth, point.period)
            share = n_pass / len(seen)
            per_tooth[j].extend(counted[c].scaled(share) for c in seen)
            passes[j] += n_pass
            if n_pass > 0.0:
                peak[j] = max(peak[j], *(float(np.max(flank_hist[c])) for c in seen))
    return ToothSpectra(
        member=member,
        flank=flank,
        cycles=tuple(concatenate(s, unit="N") for s in per_tooth),
        passes=passes,
        peak_force=peak,
        block_duration=duty.duration,
        residue=residue,
    )


@dataclass(frozen=True, eq=False)
class LoadDistribution:
    """Load duration (LDD) and load revolution (LRD) distributions over torque bins.

    Bin j holds T_j ≤ T < T_{j+1} (the last bin includes its upper edge).

    Attributes
    ----------
    edges : ndarray, shape (n_bins + 1,), N·m
        Signed torque bin edges, increasing.
    duration : ndarray, shape (n_bins,), s
        LDD_j = Σ Δt over the samples in bin j.
    pinion_revolutions : ndarray, shape (n_bins,)
        LRD_j = Σ (n/60) Δt at the pinion (= cycles per pinion tooth).
    gear_revolutions : ndarray, shape (n_bins,)
        LRD_j / u at the ring gear (= cycles per ring-gear tooth).
    duration_outside : float, s
        Time at torques outside all bins.
    """

    edges: FloatArray
    duration: FloatArray
    pinion_revolutions: FloatArray
    gear_revolutions: FloatArray
    duration_outside: float

    def __post_init__(self) -> None:
        for name in ("edges", "duration", "pinion_revolutions", "gear_revolutions"):
            object.__setattr__(self, name, readonly(getattr(self, name)))


def load_distribution(
    torque: npt.ArrayLike,
    speed_rpm: npt.ArrayLike,
    dt: npt.ArrayLike,
    edges: npt.ArrayLike,
    *,
    ratio: float,
) -> LoadDistribution:
    """LDD and LRD of a torque–speed history (docs/durability.md §3, test vector T4).

    Parameters
    ----------
    torque : array_like, shape (n,), N·m
        Pinion torque per sample (signed).
    speed_rpm : array_like, shape (n,), rpm
        Pinion speed per sample (≥ 0).
    dt : array_like, shape (n,) or scalar, s
        Time each sample stands for (≥ 0).
    edges : array_like, shape (n_bins + 1,), N·m
        Increasing torque bin edges.
    ratio : float
        u = z_g / z_p > 0.

    Returns
    -------
    LoadDistribution

    Raises
    ------
    SolverInputError
        Naming the argument for mismatched shapes, negative speeds or times, or bad edges.
    """
    t = np.asarray(torque, dtype=np.float64).reshape(-1)
    n = np.broadcast_to(np.asarray(speed_rpm, dtype=np.float64), t.shape)
    step = np.broadcast_to(np.asarray(dt, dtype=np.float64), t.shape)
    e = check_edges(edges, "edges")
    _finite(ratio, "ratio", minimum=0.0, strict=True)
    for name, arr in (("torque", t), ("speed_rpm", n), ("dt", step)):
        if not np.all(np.isfinite(arr)):
            raise SolverInputError(f"{name}: must be finite")
    if np.any(n < 0.0):
        raise SolverInputError("speed_rpm: must be ≥ 0 rpm")
    if np.any(step < 0.0):
        raise SolverInputError("dt: must be ≥ 0 s")
    inside = (t >= e[0]) & (t <= e[-1])
    ldd, _ = np.histogram(t[inside], bins=e, weights=step[inside])
    lrd, _ = np.histogram(t[inside], bins=e, weights=(n * step / 60.0)[inside])
    return LoadDistribution(
        edges=e,
        duration=ldd,
        pinion_revolutions=lrd,
        gear_revolutions=lrd / ratio,
        duration_outside=float(np.sum(step[~inside])),
    )


def duty_load_distribution(
    duty: DutyCycle, edges: npt.ArrayLike, *, ratio: float
) -> LoadDistribution:
    """LDD/LRD of a duty cycle's points (each point one sample of its duration)."""
    return load_distribution(
        [p.pinion_torque for p in duty.points],
        [p.pinion_speed_rpm for p in duty.points],
        [p.duration for p in duty.points],
        edges,
        ratio=ratio,
    )
