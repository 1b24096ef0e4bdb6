"""S-N curves for tooth-root bending and flank pitting, and the material data that carry them.

A curve is two Basquin lines through the knee (N_D, σ_D), with σ^k N = const on each:

* N(σ) = N_D (σ_D/σ)^k1 for σ > σ_D (the sloping part, "finite life");
* N(σ) = N_D (σ_D/σ)^k2 for 0 < σ ≤ σ_D, with the Miner variant fixing k2 (docs/durability.md §5):
  ``"original"`` k2 = ∞ (no damage below the knee), ``"elementary"`` k2 = k1, ``"haibach"``
  k2 = 2 k1 − 1, or an explicit ``slope_below_knee``.

σ is the cycle's stress *range*. The ISO curves are for pulsating loading (R ≈ 0) and state the
cycle's peak stress; a tooth's main cycle per pass runs from zero, so range = peak there. Ripple
sub-cycles at R > 0 are also rated by their range, without a mean-stress correction (an
approximation; they are small).

Default material, :func:`iso_case_carburized` (case-carburized steel, ISO 6336 "Eh", quality
MQ). Which numbers are checked and which are not (docs/durability.md §5, §10):

========================  ======================  ==============================================
value                     default                 status
========================  ======================  ==============================================
pitting knee N_D          5e7 cycles              ISO 6336-2 Z_NT line "St, V, GGG, GTS, Eh, IF"
                                                  (Z_NT = 1.6 at 1e5, 1.0 at 5e7), as coded in
                                                  gfsReboucas/Drivetrain ISO_6336.m: checked
pitting slope k1          13.2225                 ln(5e7/1e5)/ln 1.6, derived from that line
pitting static cycles     1e5                     same line (Z_NT = 1.6 plateau)
pitting knee σ_Hlim       1500 MPa                ISO 6336-5 Eh MQ, **unverified** (memory)
bending knee N_D          3e6 cycles              ISO 6336-3 Y_NT, **unverified** (memory)
bending slope k1          8.7378                  ln(3e6/1e3)/ln 2.5 from that Y_NT table,
                                                  **unverified**
bending static cycles     1e3                     same table, **unverified**
bending knee σ_FE         1000 MPa                σ_Flim = 500 MPa × Y_ST = 2 (ISO 6336-5/-3),
                                                  both **unverified**; applies to a root stress
                                                  that includes Y_F·Y_S (stress.py)
below the knee            Haibach, k2 = 2k1 − 1   Haibach's rule (pyLife ``miner_haibach``)
critical damage D_crit    1.0                     Miner; 0.5 with Haibach has been reported for
                                                  carburized gears (AGMA 2000FTM10)
========================  ======================  ==============================================

The ISO life-factor lines beyond the knee (to 0.85 at 1e10, "not optimal" conditions) correspond
to k2 = 32.6 (pitting) and 49.9 (bending); pass them as ``slope_below_knee`` to use them.

Examples
--------
>>> c = SNCurve(knee_stress=500e6, knee_cycles=3e6, slope=8.7378, miner="elementary")
>>> f"{c.cycles_to_failure(600e6):.4g}"
'6.099e+05'
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from solver.errors import SolverInputError
from solver.vocabulary import MINER_VARIANTS, FailureMode, MinerVariant

FloatArray = npt.NDArray[np.float64]


#: ISO 6336-2 pitting life factor of case-carburized steel at the static limit (N ≤ 1e5) and
#: the knee (5e7): Z_NT = 1.6 and 1.0 (gfsReboucas/Drivetrain ISO_6336.m ``life_factor``).
ISO_PITTING_STATIC_CYCLES = 1e5
ISO_PITTING_KNEE_CYCLES = 5e7
ISO_PITTING_STATIC_FACTOR = 1.6
#: ISO 6336-3 bending life factor of case-carburized steel: Y_NT = 2.5 at N ≤ 1e3, 1.0 at 3e6
#: (unverified: from memory of the table, docs/durability.md §5).
ISO_BENDING_STATIC_CYCLES = 1e3
ISO_BENDING_KNEE_CYCLES = 3e6
ISO_BENDING_STATIC_FACTOR = 2.5
#: σ_Hlim and σ_Flim of ISO 6336-5 case-carburized steel, quality MQ, Pa (unverified), and the
#: stress-correction factor Y_ST = 2 of the reference test gear (unverified).
ISO_EH_MQ_SIGMA_HLIM = 1500e6
ISO_EH_MQ_SIGMA_FLIM = 500e6
ISO_Y_ST = 2.0


def _real(value: object) -> bool:
    """A real number, not a boolean (``True`` is not 1.0 here)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def _basquin_slope(static_cycles: float, knee_cycles: float, static_factor: float) -> float:
    """k with σ^k N = const through (N_static, f σ_D) and (N_D, σ_D)."""
    return math.log(knee_cycles / static_cycles) / math.log(static_factor)


@dataclass(frozen=True)
class SNCurve:
    """A two-slope S-N (Wöhler) curve in stress range.

    Attributes
    ----------
    knee_stress : float, Pa
        σ_D, the stress at the knee (endurance limit of the sloping part).
    knee_cycles : float
        N_D, cycles at the knee.
    slope : float
        k1 of σ^k1 N = const above the knee.
    miner : {"original", "elementary", "haibach"}
        Variant below the knee (module docstring); ignored if ``slope_below_knee`` is given.
    slope_below_knee : float or None
        Explicit k2 (≥ k1, may be ``inf``); ``None`` takes it from ``miner``.
    static_cycles : float or None
        Cycles below which the standard's life factor stops rising (the static, low-cycle
        strength); it sets :attr:`static_strength` for the overload check only. The damage
        itself follows the k1 line at all stresses above the knee.
    name : str
        What the curve is, for provenance.
    """

    knee_stress: float
    knee_cycles: float
    slope: float
    miner: MinerVariant = "haibach"
    slope_below_knee: float | None = None
    static_cycles: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        for field, value in (
            ("knee_stress", self.knee_stress),
            ("knee_cycles", self.knee_cycles),
            ("slope", self.slope),
        ):
            if not (_real(value) and math.isfinite(value) and value > 0.0):
                raise SolverInputError(f"{field}: must be a finite number > 0, got {value!r}")
        if self.miner not in MINER_VARIANTS:
            raise SolverInputError(
                f"miner: must be one of {list(MINER_VARIANTS)}, got {self.miner!r}"
            )
        k2 = self.slope_below_knee
        if k2 is not None and not (_real(k2) and k2 >= self.slope):
            raise SolverInputError(
                f"slope_below_knee: must be ≥ slope ({self.slope:g}) or inf, got {k2!r}"
            )
        s = self.static_cycles
        if s is not None and not (
            _real(s) and math.isfinite(s) and 0.0 < s < self.knee_cycles
        ):
            raise SolverInputError(
                f"static_cycles: must be > 0 and below knee_cycles ({self.knee_cycles:g}), "
                f"got {s!r}"
            )

    @property
    def slope_low(self) -> float:
        """k2, the slope below the knee (``inf`` for Miner-original)."""
        if self.slope_below_knee is not None:
            return float(self.slope_below_knee)
        return {
            "original": math.inf,
            "elementary": self.slope,
            "haibach": 2.0 * self.slope - 1.0,
        }[self.miner]

    @property
    def static_strength(self) -> float:
        """σ on the k1 line at ``static_cycles``, Pa (``inf`` when not given)."""
        if self.static_cycles is None:
            return math.inf
        return float(
            self.knee_stress * (self.knee_cycles / self.static_cycles) ** (1.0 / self.slope)
        )

    def cycles_to_failure(self, stress: npt.ArrayLike) -> FloatArray:
        """N(σ), cycles to failure at stress range σ (Pa), shape of σ; ``inf`` where σ ≤ 0 (and,
        Miner-original, where σ ≤ σ_D)."""
        d = self.damage_per_cycle(stress)
        with np.errstate(divide="ignore"):
            out: FloatArray = np.where(d > 0.0, 1.0 / d, np.inf)
        return out

    def damage_per_cycle(self, stress: npt.ArrayLike) -> FloatArray:
        """1/N(σ), shape of σ (0 for σ ≤ 0 and, Miner-original, for σ ≤ σ_D)."""
        s = np.asarray(stress, dtype=np.float64)
        x = np.where(s > 0.0, s, 0.0) / self.knee_stress
        above = x > 1.0
        low = self.slope_low
        d_low = np.zeros_like(x) if math.isinf(low) else x**low
        out: FloatArray = np.where(above, x**self.slope, d_low) / self.knee_cycles
        return out


@dataclass(frozen=True)
class MaterialData:
    """S-N data of one material for both failure modes.

    Attributes
    ----------
    name : str
    bending : SNCurve
        Tooth-root bending, in root stress range σ_F (Pa).
    contact : SNCurve
        Flank pitting, in contact stress range σ_H (Pa).
    critical_damage : float
        D_crit, the Miner sum at failure (> 0).
    source : str
        Where the numbers come from (provenance).
    """

    name: str
    bending: SNCurve
    contact: SNCurve
    critical_damage: float = 1.0
    source: str = ""

    def __post_init__(self) -> None:
        d = self.critical_damage
        if not (_real(d) and math.isfinite(d) and d > 0.0):
            raise SolverInputError(f"critical_damage: must be a finite number > 0, got {d!r}")

    def curve(self, mode: FailureMode) -> SNCurve:
        """The curve of ``mode``."""
        return self.bending if mode == "bending" else self.contact


def iso_case_carburized(miner: MinerVariant = "haibach") -> MaterialData:
    """Case-carburized steel (ISO 6336 Eh, MQ) with ISO-style slopes and knees.

    Parameters
    ----------
    miner : {"original", "elementary", "haibach"}
        Variant below the knee for both curves.

    Returns
    -------
    MaterialData
        See the module docstring for which values are checked and which are not.

    Examples
    --------
    >>> m = iso_case_carburized()
    >>> round(m.contact.slope, 4), round(m.bending.slope, 4)
    (13.2225, 8.7378)
    >>> round(m.contact.static_strength / m.contact.knee_stress, 6)
    1.6
    """
    contact = SNCurve(
        knee_stress=ISO_EH_MQ_SIGMA_HLIM,
        knee_cycles=ISO_PITTING_KNEE_CYCLES,
        slope=_basquin_slope(
            ISO_PITTING_STATIC_CYCLES, ISO_PITTING_KNEE_CYCLES, ISO_PITTING_STATIC_FACTOR
        ),
        miner=miner,
        static_cycles=ISO_PITTING_STATIC_CYCLES,
        name="ISO 6336-2 Z_NT (Eh), sigma_Hlim 1500 MPa (unverified)",
    )
    bending = SNCurve(
        knee_stress=ISO_EH_MQ_SIGMA_FLIM * ISO_Y_ST,
        knee_cycles=ISO_BENDING_KNEE_CYCLES,
        slope=_basquin_slope(
            ISO_BENDING_STATIC_CYCLES, ISO_BENDING_KNEE_CYCLES, ISO_BENDING_STATIC_FACTOR
        ),
        miner=miner,
        static_cycles=ISO_BENDING_STATIC_CYCLES,
        name="ISO 6336-3 Y_NT (Eh, unverified), sigma_Flim 500 MPa x Y_ST 2 (unverified)",
    )
    return MaterialData(
        name="case-carburized steel, ISO 6336 Eh MQ (defaults)",
        bending=bending,
        contact=contact,
        source="hypodyn defaults, docs/durability.md; knee stresses and bending slope unverified",
    )


_CURVE_FIELDS = {f.name for f in fields(SNCurve)}
_MATERIAL_FIELDS = {"name", "bending", "contact", "critical_damage", "source"}


def _curve_from_mapping(data: Any, base: SNCurve, where: str) -> SNCurve:
    if not isinstance(data, Mapping):
        raise SolverInputError(f"{where}: must be an object, got {type(data).__name__}")
    unknown = sorted(set(data) - _CURVE_FIELDS)
    if unknown:
        raise SolverInputError(
            f"{where}.{unknown[0]}: unknown field (allowed: {sorted(_CURVE_FIELDS)})"
        )
    values: dict[str, Any] = {k: (math.inf if v == "inf" else v) for k, v in data.items()}
    try:
        return replace(base, **values)
    except SolverInputError as exc:
        raise SolverInputError(f"{where}.{exc}") from None


def material_from_mapping(
    data: Mapping[str, Any], base: MaterialData | None = None
) -> MaterialData:
    """Material data from a mapping (parsed JSON); missing fields keep ``base``'s values.

    Parameters
    ----------
    data : mapping
        ``{"name", "source", "critical_damage", "bending": {...}, "contact": {...}}``, each curve
        with any of the :class:`SNCurve` fields (stresses in Pa; ``"inf"`` allowed for
        ``slope_below_knee``).
    base : MaterialData, optional
        Defaults for missing fields; :func:`iso_case_carburized` if not given.

    Returns
    -------
    MaterialData

    Raises
    ------
    SolverInputError
        Naming the field (``material.bending.slope``) for an unknown field or a bad value.

    Examples
    --------
    >>> m = material_from_mapping({"bending": {"knee_stress": 9.0e8}})
    >>> m.bending.knee_stress, m.contact.knee_stress
    (900000000.0, 1500000000.0)
    """
    base = base or iso_case_carburized()
    if not isinstance(data, Mapping):
        raise SolverInputError("material: must be an object")
    unknown = sorted(set(data) - _MATERIAL_FIELDS)
    if unknown:
        raise SolverInputError(
            f"material.{unknown[0]}: unknown field (allowed: {sorted(_MATERIAL_FIELDS)})"
        )
    bending = _curve_from_mapping(data.get("bending", {}), base.bending, "material.bending")
    contact = _curve_from_mapping(data.get("contact", {}), base.contact, "material.contact")
    try:
        return MaterialData(
            name=str(data.get("name", base.name)),
            bending=bending,
            contact=contact,
            critical_damage=data.get("critical_damage", base.critical_damage),
            source=str(data.get("source", base.source)),
        )
    except SolverInputError as exc:
        raise SolverInputError(f"material.{exc}") from None
