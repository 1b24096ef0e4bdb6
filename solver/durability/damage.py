"""Palmgren–Miner damage, life, spectrum safety factors and equivalent torque
(docs/durability.md §6).

* Damage of a stress spectrum per block: D = Σ_i n_i / N(σ_i), σ_i the cycle's stress range
  and N the S-N curve (:class:`~solver.durability.sn.SNCurve`, with its Miner variant).
* Life: L = D_crit / D blocks, i.e. L · T_block seconds, the block repeating unchanged.
* Spectrum safety factor on stress: the S with R · D(S σ_i) = D_crit, R = t_required / T_block
  the repeats of the block in the required life (ISO 6336-6 flow, its Fig. 4). When every cycle
  stays on one slope k, D(S σ) = S^k D(σ) and S = (D_crit / (R D))^(1/k) in closed form; in
  general S is found by Brent's method on log S (D is monotone in S). S > 1 means the spectrum
  may grow by S before the required life is used up.
* Equivalent torque: T_eq = (Σ n_i |T_i|^p / Σ n_i)^(1/p) with n_i the pinion revolutions at
  point i (ISO 6336-6 Annex A style). The exponent is that of the S-N curve in torque terms:
  p = k1 for bending (σ_F ∝ T) and p = k1/2 for pitting (σ_H ∝ √T); that exponent choice is
  derived here, not read from the Annex table (unverified, docs/durability.md §6).

Examples
--------
>>> import numpy as np
>>> from solver.durability.cycles import CycleSpectrum
>>> from solver.durability.sn import SNCurve
>>> curve = SNCurve(500e6, 3e6, 8.7378, miner="elementary")
>>> s = CycleSpectrum([0.0, 0.0], [600e6, 700e6], [1e5, 2e4], unit="Pa")
>>> round(miner_damage(s, curve), 4), round(safety_factor(s, curve), 4)
(0.2901, 1.1522)
>>> round(equivalent_load([100.0, 200.0], [1e6, 1e6], 8.7378), 1)
184.8
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq

from solver.durability.cycles import CycleSpectrum
from solver.durability.sn import MaterialData, SNCurve
from solver.durability.spectra import DutyCycle, ToothSpectra
from solver.durability.stress import MODES, Mode, StressFactors, stress_spectrum
from solver.errors import SolverInputError
from solver.readonly import freeze_fields
from solver.vocabulary import Flank, Member

FloatArray = npt.NDArray[np.float64]

#: Relative tolerance of the safety-factor root in log S (a few ulps of S).
SAFETY_XTOL = 1e-14
#: Largest bracket search for the safety factor, in factors of e on S.
SAFETY_MAX_DECADES = 200


def _check_stress(spectrum: CycleSpectrum) -> None:
    if spectrum.unit != "Pa":
        raise SolverInputError(
            f"spectrum.unit: damage needs a stress spectrum in Pa, got {spectrum.unit!r}"
        )


def miner_damage(spectrum: CycleSpectrum, curve: SNCurve) -> float:
    """D = Σ n_i / N(σ_i) of a stress spectrum (ranges in Pa).

    Raises
    ------
    SolverInputError
        If the spectrum is not in Pa.
    """
    _check_stress(spectrum)
    return float(np.sum(spectrum.count * curve.damage_per_cycle(spectrum.range)))


def life_blocks(damage: float, critical_damage: float = 1.0) -> float:
    """Repeats of the block to failure, D_crit / D (``inf`` for D = 0)."""
    if not (math.isfinite(damage) and damage >= 0.0):
        raise SolverInputError(f"damage: must be finite and ≥ 0, got {damage!r}")
    return math.inf if damage == 0.0 else critical_damage / damage


def safety_factor(
    spectrum: CycleSpectrum,
    curve: SNCurve,
    *,
    repeats: float = 1.0,
    critical_damage: float = 1.0,
) -> float:
    """The factor S on all stresses with ``repeats`` · D(S σ) = D_crit.

    Parameters
    ----------
    spectrum : CycleSpectrum
        Stress cycles of one block, Pa.
    curve : SNCurve
    repeats : float
        Blocks in the required life (> 0).
    critical_damage : float
        D_crit (> 0).

    Returns
    -------
    float
        S (``inf`` when the spectrum has no cycle of positive range).

    Raises
    ------
    SolverInputError
        If ``repeats`` or ``critical_damage`` is not a finite number > 0.
    """
    _check_stress(spectrum)
    for name, v in (("repeats", repeats), ("critical_damage", critical_damage)):
        if not (math.isfinite(v) and v > 0.0):
            raise SolverInputError(f"{name}: must be a finite number > 0, got {v!r}")
    live = spectrum.range > 0.0
    if not np.any(live & (spectrum.count > 0.0)):
        return math.inf
    stress, count = spectrum.range[live], spectrum.count[live]

    def excess(log_s: float) -> float:
        d = repeats * float(np.sum(count * curve.damage_per_cycle(math.exp(log_s) * stress)))
        return d / critical_damage - 1.0

    closed = _closed_form(stress, count, curve, repeats, critical_damage)
    if closed is not None:
        return closed
    hi = max(0.0, math.log(curve.knee_stress / float(np.max(stress)))) + 1.0
    steps = 0
    while excess(hi) <= 0.0 and steps < SAFETY_MAX_DECADES:
        hi, steps = hi + 1.0, steps + 1
    lo = hi - 1.0
    while excess(lo) > 0.0 and steps < 2 * SAFETY_MAX_DECADES:
        lo, steps = lo - 1.0, steps + 1
    root = brentq(excess, lo, hi, xtol=SAFETY_XTOL, rtol=4.0 * np.finfo(float).eps)
    return float(math.exp(root))


def _closed_form(
    stress: FloatArray, count: FloatArray, curve: SNCurve, repeats: float, critical: float
) -> float | None:
    """S = (D_crit/(R D))^(1/k) if every cycle lies on the same finite slope k before and after
    scaling; ``None`` otherwise."""
    d = repeats * float(np.sum(count * curve.damage_per_cycle(stress)))
    if d <= 0.0:
        return None
    above = stress > curve.knee_stress
    if np.all(above):
        k = curve.slope
    elif not np.any(above) and math.isfinite(curve.slope_low):
        k = curve.slope_low
    else:
        return None
    s = (critical / d) ** (1.0 / k)
    still = s * stress > curve.knee_stress
    return s if np.array_equal(still, above) else None


def equivalent_load(loads: npt.ArrayLike, counts: npt.ArrayLike, exponent: float) -> float:
    """(Σ n_i |L_i|^p / Σ n_i)^(1/p), in the unit of ``loads``.

    Raises
    ------
    SolverInputError
        If the shapes differ, a count is negative, all counts are zero or p ≤ 0.
    """
    x = np.abs(np.asarray(loads, dtype=np.float64).reshape(-1))
    n = np.asarray(counts, dtype=np.float64).reshape(-1)
    if x.shape != n.shape:
        raise SolverInputError(f"counts: shape {n.shape} does not match loads {x.shape}")
    if not (math.isfinite(exponent) and exponent > 0.0):
        raise SolverInputError(f"exponent: must be a finite number > 0, got {exponent!r}")
    if np.any(~np.isfinite(n)) or np.any(n < 0.0) or float(np.sum(n)) <= 0.0:
        raise SolverInputError("counts: must be finite, ≥ 0 and not all zero")
    top = float(np.max(x))
    if top == 0.0:
        return 0.0
    # scaled by the largest load so that x^p cannot overflow
    mean = float(np.sum(n * (x / top) ** exponent) / np.sum(n))
    return float(top * mean ** (1.0 / exponent))


def torque_exponent(curve: SNCurve, mode: Mode) -> float:
    """Equivalent-torque exponent p: k1 for bending (σ ∝ T), k1/2 for contact (σ ∝ √T)."""
    if mode not in MODES:
        raise SolverInputError(f"mode: must be one of {list(MODES)}, got {mode!r}")
    return curve.slope if mode == "bending" else 0.5 * curve.slope


def equivalent_torque(duty: DutyCycle, exponent: float) -> float:
    """T_eq (N·m) of a duty cycle, weighted by pinion revolutions per point."""
    return equivalent_load(
        [p.pinion_torque for p in duty.points],
        [p.pinion_revolutions() for p in duty.points],
        exponent,
    )


@dataclass(frozen=True, eq=False)
class ToothDamage:
    """Miner damage per tooth of one member, flank and failure mode over one block.

    Attributes
    ----------
    member : {"pinion", "gear"}
    flank : {"drive", "coast"}
    mode : {"bending", "contact"}
    damage : ndarray, shape (n_teeth,)
        D per block.
    life_blocks : ndarray, shape (n_teeth,)
        D_crit / D (``inf`` where D = 0).
    life : ndarray, shape (n_teeth,), s
        ``life_blocks`` × ``block_duration``.
    safety_factor : ndarray, shape (n_teeth,)
        Factor on stress reaching D_crit at ``required_life`` (``inf`` if never loaded).
    max_stress : ndarray, shape (n_teeth,), Pa
        Stress at the largest flank force of the block (the static check).
    max_force : ndarray, shape (n_teeth,), N
        The largest flank force of the block.
    passes : ndarray, shape (n_teeth,)
        Mesh passes per block.
    cycles : ndarray, shape (n_teeth,)
        Counted cycles per block (main cycles and ripple sub-cycles).
    static_strength : float, Pa
        :attr:`~solver.durability.sn.SNCurve.static_strength` of the curve.
    block_duration : float, s
    required_life : float, s
    critical_damage : float
    curve : SNCurve
    factors : StressFactors
    """

    member: Member
    flank: Flank
    mode: Mode
    damage: FloatArray
    life_blocks: FloatArray
    life: FloatArray
    safety_factor: FloatArray
    max_stress: FloatArray
    max_force: FloatArray
    passes: FloatArray
    cycles: FloatArray
    static_strength: float
    block_duration: float
    required_life: float
    critical_damage: float
    curve: SNCurve
    factors: StressFactors

    def __post_init__(self) -> None:
        freeze_fields(self, (
            "damage",
            "life_blocks",
            "life",
            "safety_factor",
            "max_stress",
            "max_force",
            "passes",
            "cycles",
        ))

    @property
    def worst_tooth(self) -> int:
        """Index of the tooth with the largest damage (the first of equals)."""
        return int(np.argmax(self.damage))

    @property
    def static_ok(self) -> FloatArray:
        """1.0 where ``max_stress`` ≤ ``static_strength``, else 0.0, shape (n_teeth,)."""
        out: FloatArray = (self.max_stress <= self.static_strength).astype(np.float64)
        return out


def tooth_damage(
    spectra: ToothSpectra,
    factors: StressFactors,
    mode: Mode,
    material: MaterialData,
    *,
    required_life: float,
) -> ToothDamage:
    """Damage, life and safety factor per tooth for one failure mode.

    Parameters
    ----------
    spectra : ToothSpectra
        Force cycles per tooth over one block (N).
    factors : StressFactors
        c_F, c_H of the member and flank; the force already holds the dynamics, so no K_v.
    mode : {"bending", "contact"}
    material : MaterialData
        Its ``bending`` or ``contact`` curve and ``critical_damage``.
    required_life : float, s
        Life at which the safety factor is taken (> 0).

    Returns
    -------
    ToothDamage

    Raises
    ------
    SolverInputError
        For an unknown mode, a block of zero duration or a non-positive required life.
    """
    if mode not in MODES:
        raise SolverInputError(f"mode: must be one of {list(MODES)}, got {mode!r}")
    if not (math.isfinite(required_life) and required_life > 0.0):
        raise SolverInputError(f"required_life: must be > 0 s, got {required_life!r}")
    if not spectra.block_duration > 0.0:
        raise SolverInputError("duty: the block duration (Σ durations) must be > 0 s")
    curve = material.curve(mode)
    d_crit = material.critical_damage
    repeats = required_life / spectra.block_duration
    stresses = [stress_spectrum(c, factors, mode) for c in spectra.cycles]
    damage = np.array([miner_damage(s, curve) for s in stresses])
    blocks = np.array([life_blocks(float(d), d_crit) for d in damage])
    safety = np.array(
        [safety_factor(s, curve, repeats=repeats, critical_damage=d_crit) for s in stresses]
    )
    peak = spectra.peak_force
    max_stress = factors.factor(mode) * (peak if mode == "bending" else np.sqrt(peak))
    return ToothDamage(
        member=spectra.member,
        flank=spectra.flank,
        mode=mode,
        damage=damage,
        life_blocks=blocks,
        life=blocks * spectra.block_duration,
        safety_factor=safety,
        max_stress=max_stress,
        max_force=peak,
        passes=spectra.passes,
        cycles=np.array([c.total_count for c in spectra.cycles]),
        static_strength=curve.static_strength,
        block_duration=spectra.block_duration,
        required_life=required_life,
        critical_damage=d_crit,
        curve=curve,
        factors=factors,
    )
