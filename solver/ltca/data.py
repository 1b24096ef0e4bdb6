"""In-memory LTCA results: contact cells per load case and roll angle.

Conventions (see ``docs/ltca-format.md``):

* Positions and normals are in the design's global frame (the frame in which the body frames are
  given; for the reference design, the gear frame). Units: m, N, rad.
* A cell normal is the unit vector along the contact force **on the gear**. On the drive flank
  Σ f n · (Z_g × (r − O_g)) > 0 for every tooth pair.
* Roll angles are pinion roll angles φ on a uniform grid over exactly one mesh cycle
  Δφ = 2π/N_p, endpoint excluded: φ_k = φ_0 + k Δφ / n_roll.
* Tooth pairs are labelled by integers j counting pinion pitches: pair j + 1 enters mesh one
  pitch after pair j, so pair j at roll φ + Δφ is in the state pair j − 1 is in at φ.
* Angular transmission errors are gear-referred gear lag, rad: Δθ_g = (N_p/N_g) θ_p − θ_g,
  positive when the gear lags its kinematic position (the sense in which the translational TE
  e = λ_gz Δθ_g is an approach along the line of action, and the model's angular DTE).
  ``te_loaded`` is the loaded TE of the whole mesh; ``te_unloaded`` is each pair's own
  unloaded TE: the gear lag at which that pair first touches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Flank codes in ``ContactCells.flank``.
DRIVE = 0
COAST = 1
FLANKS = ("drive", "coast")

#: Version of the neutral LTCA format this code reads and writes.
FORMAT_NAME = "hypodyn-ltca"
FORMAT_VERSION = 1


def _frozen(
    a: npt.ArrayLike, dtype: type, shape_tail: tuple[int, ...], name: str
) -> npt.NDArray[Any]:
    arr: npt.NDArray[Any] = np.array(a, dtype=dtype, copy=True)
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise ValueError(
            f"{name} must have shape (n, {', '.join(map(str, shape_tail))}), got {arr.shape}"
        )
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class ContactCells:
    """Contact cells of one load case, all roll angles together (n cells).

    Attributes
    ----------
    roll_index : ndarray of int, shape (n,)
        Index into the load case's ``roll_angles``.
    pair : ndarray of int, shape (n,)
        Tooth-pair label j.
    flank : ndarray of int, shape (n,)
        ``DRIVE`` (0) or ``COAST`` (1).
    position : ndarray, shape (n, 3), m
        Cell centre r_i in the global frame.
    normal : ndarray, shape (n, 3)
        Unit normal n_i along the force on the gear.
    force : ndarray, shape (n,), N
        Normal contact force f_i ≥ 0.
    area : ndarray, shape (n,), m², or None
        Cell area where the LTCA reported it (then pressure = force / area).
    """

    roll_index: IntArray
    pair: IntArray
    flank: IntArray
    position: FloatArray
    normal: FloatArray
    force: FloatArray
    area: FloatArray | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "roll_index", _frozen(self.roll_index, np.int64, (), "roll_index"))
        n = self.roll_index.shape[0]
        set_(self, "pair", _frozen(self.pair, np.int64, (), "pair"))
        set_(self, "flank", _frozen(self.flank, np.int64, (), "flank"))
        set_(self, "position", _frozen(self.position, np.float64, (3,), "position"))
        set_(self, "normal", _frozen(self.normal, np.float64, (3,), "normal"))
        set_(self, "force", _frozen(self.force, np.float64, (), "force"))
        if self.area is not None:
            set_(self, "area", _frozen(self.area, np.float64, (), "area"))
        for name in ("pair", "flank", "position", "normal", "force", "area"):
            arr = getattr(self, name)
            if arr is not None and arr.shape[0] != n:
                raise ValueError(f"cells.{name} has {arr.shape[0]} rows, roll_index has {n}")

    def __len__(self) -> int:
        return int(self.roll_index.shape[0])

    def select(self, mask: npt.NDArray[np.bool_]) -> ContactCells:
        """The cells where ``mask`` is true."""
        return ContactCells(
            self.roll_index[mask],
            self.pair[mask],
            self.flank[mask],
            self.position[mask],
            self.normal[mask],
            self.force[mask],
            None if self.area is None else self.area[mask],
        )


@dataclass(frozen=True, eq=False)
class LtcaLoadCase:
    """LTCA results at one pinion torque over one mesh cycle.

    Attributes
    ----------
    pinion_torque : float, N·m
        Pinion torque of this load case (> 0 drive, < 0 coast).
    roll_angles : ndarray, shape (n_roll,), rad
        Pinion roll angles, uniform over one mesh cycle, endpoint excluded.
    te_loaded : ndarray, shape (n_roll,), rad
        Loaded angular TE, gear-referred.
    pairs : ndarray of int, shape (n_pairs,)
        Tooth-pair labels present in this load case, ascending.
    te_unloaded : ndarray, shape (n_roll, n_pairs), rad
        Each pair's unloaded angular TE, gear-referred; NaN where the pair has no cells.
    cells : ContactCells
    """

    pinion_torque: float
    roll_angles: FloatArray
    te_loaded: FloatArray
    pairs: IntArray
    te_unloaded: FloatArray
    cells: ContactCells

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "pinion_torque", float(self.pinion_torque))
        set_(self, "roll_angles", _frozen(self.roll_angles, np.float64, (), "roll_angles"))
        set_(self, "te_loaded", _frozen(self.te_loaded, np.float64, (), "te_loaded"))
        set_(self, "pairs", _frozen(self.pairs, np.int64, (), "pairs"))
        n_roll, n_pairs = self.roll_angles.shape[0], self.pairs.shape[0]
        te0 = np.array(self.te_unloaded, dtype=np.float64, copy=True)
        if te0.shape != (n_roll, n_pairs):
            raise ValueError(f"te_unloaded must have shape ({n_roll}, {n_pairs}), got {te0.shape}")
        te0.flags.writeable = False
        set_(self, "te_unloaded", te0)
        if self.te_loaded.shape[0] != n_roll:
            raise ValueError("te_loaded must have one value per roll angle")

    @property
    def n_roll(self) -> int:
        return int(self.roll_angles.shape[0])


@dataclass(frozen=True)
class LtcaSource:
    """Provenance of LTCA data."""

    tool: str = "unknown"
    version: str = ""
    notes: str = ""


@dataclass(frozen=True, eq=False)
class LtcaData:
    """LTCA results for one gear pair: one or more load cases, ascending in torque.

    Attributes
    ----------
    teeth_pinion, teeth_gear : int
        Tooth counts N_p and N_g.
    load_cases : tuple of LtcaLoadCase
        Sorted by ascending pinion torque.
    source : LtcaSource
        Which tool produced the data.
    """

    teeth_pinion: int
    teeth_gear: int
    load_cases: tuple[LtcaLoadCase, ...]
    source: LtcaSource = field(default_factory=LtcaSource)

    @property
    def mesh_pitch(self) -> float:
        """Δφ = 2π / N_p, rad."""
        return 2.0 * np.pi / self.teeth_pinion

    def load_case(self, pinion_torque: float, rtol: float = 1e-9) -> LtcaLoadCase:
        """The load case at ``pinion_torque`` (N·m); ``KeyError`` naming the available ones."""
        for lc in self.load_cases:
            if abs(lc.pinion_torque - pinion_torque) <= rtol * max(1.0, abs(pinion_torque)):
                return lc
        have = ", ".join(f"{lc.pinion_torque:g}" for lc in self.load_cases)
        raise KeyError(f"no load case at pinion torque {pinion_torque:g} N·m (have: {have})")
