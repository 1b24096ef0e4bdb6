"""Root and contact stress from the per-tooth normal force (docs/durability.md §4).

Both stresses come from one reference calculation per tooth position, through factors:

* root (bending): σ_F = c_F · F, linear elastic, c_F in Pa/N;
* contact: σ_H = c_H · √F, Hertz line contact (the ISO 6336-2 / ISO 10300-2 and AGMA convention
  on the virtual cylindrical gear), c_H in Pa/√N.

F is the simulated tooth normal force, which already contains the internal dynamics: the
dynamic factor K_v is **not** applied again, and nothing in this module takes it. K_A is replaced
by the duty cycle; the load-sharing factors Z_ε, Y_ε are 1 for a per-tooth force; K_Hβ, K_Fβ
(face-load distribution) are 1 here: fold them into user factors if the model does not resolve
the face load.

The factors are supplied by the user (from LTCA/FE or a rating standard) or derived by
:func:`reference_stress_factors` from the blank geometry at the mean point (the built-in LTCA's
:func:`~solver.ltca.builtin.ltca_geometry`), a documented simplification:

* contact: Hertz line contact of the normal-section virtual gears at the mean point, relative
  radius R' = ρ_p ρ_g/(ρ_p + ρ_g) with ρ = r_v sin αₙ (r_v the virtual pitch radii), the force
  spread over one contact line across the face, L = b / cos β_b (b the face width, β_b the base
  spiral angle), so c_H = √(E*/(π R' L)), E* = [(1−ν₁²)/E₁ + (1−ν₂²)/E₂]⁻¹;
* bending: the ISO 6336-3 / ISO 10300-3 form σ_F = F_mt/(b m_mn) · Y_FS with the tangential
  force of the member at the mean point F_mt = F cos αₙ cos β_m (β_m the member's mean spiral
  angle: the projection is from memory of ISO 10300-1, unverified) and a combined form and
  stress-correction factor Y_FS = Y_F Y_S (default 4.4, an engineering estimate for z_vn ≈ 20–60
  without profile shift, **not** from the standard's tables); Y_β = Y_ε = 1.

Examples
--------
>>> h = hertz_line_contact(1.0e6, 0.015, effective_modulus(206e9, 0.3, 206e9, 0.3))
>>> round(h.half_width * 1e3, 3), round(h.max_pressure / 1e6)
(0.411, 1550)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.durability.cycles import CycleSpectrum
from solver.errors import SolverInputError
from solver.ltca.builtin import BuiltinGeometry, ltca_geometry
from solver.vocabulary import FAILURE_MODES, FLANKS, MEMBERS, FailureMode, Flank, Member

FloatArray = npt.NDArray[np.float64]

#: Failure modes (the durability package's short names for the vocabulary's).
Mode = FailureMode
MODES: tuple[Mode, ...] = FAILURE_MODES

#: Combined form and stress-correction factor Y_F·Y_S of the simplified bending formula.
#: Engineering estimate (typical ISO 6336-3 values for 20–60 virtual teeth, x = 0), unverified.
DEFAULT_FORM_FACTOR = 4.4


def _positive(value: float, name: str) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise SolverInputError(f"{name}: must be a finite number > 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class StressFactors:
    """Force-to-stress factors of one member and flank.

    Attributes
    ----------
    bending : float, Pa/N
        c_F in σ_F = c_F F.
    contact : float, Pa/N^0.5
        c_H in σ_H = c_H √F.
    source : str
        How the factors were obtained (provenance).
    """

    bending: float
    contact: float
    source: str = "user"

    def __post_init__(self) -> None:
        _positive(self.bending, "stress_factors.bending")
        _positive(self.contact, "stress_factors.contact")

    def factor(self, mode: Mode) -> float:
        """c_F for ``"bending"``, c_H for ``"contact"``."""
        return self.bending if mode == "bending" else self.contact


@dataclass(frozen=True)
class HertzContact:
    """Hertz line contact (2-D cylinders) under a load per unit length.

    Attributes
    ----------
    half_width : float, m
        b_H = √(4 w R'/(π E*)).
    max_pressure : float, Pa
        p0 = 2 w/(π b_H) = √(w E*/(π R')).
    mean_pressure : float, Pa
        p_mean = w/(2 b_H) = (π/4) p0.
    """

    half_width: float
    max_pressure: float
    mean_pressure: float


def effective_modulus(
    youngs_1: float, poisson_1: float, youngs_2: float, poisson_2: float
) -> float:
    """E* = [(1−ν₁²)/E₁ + (1−ν₂²)/E₂]⁻¹, Pa (moduli in Pa).

    Examples
    --------
    >>> round(effective_modulus(206e9, 0.3, 206e9, 0.3) / 1e6)
    113187
    """
    for v, name in ((poisson_1, "poisson_1"), (poisson_2, "poisson_2")):
        if not (math.isfinite(v) and 0.0 <= v < 0.5):
            raise SolverInputError(f"{name}: must be in [0, 0.5), got {v!r}")
    e1, e2 = _positive(youngs_1, "youngs_1"), _positive(youngs_2, "youngs_2")
    return 1.0 / ((1.0 - poisson_1**2) / e1 + (1.0 - poisson_2**2) / e2)


def hertz_line_contact(
    load_per_length: float, relative_radius: float, modulus: float
) -> HertzContact:
    """Half-width and pressures of a Hertz line contact (docs/durability.md §4, test vector T5).

    Parameters
    ----------
    load_per_length : float, N/m
        w ≥ 0.
    relative_radius : float, m
        R' = ρ₁ρ₂/(ρ₁ + ρ₂) > 0.
    modulus : float, Pa
        E* from :func:`effective_modulus`.

    Returns
    -------
    HertzContact
    """
    r = _positive(relative_radius, "relative_radius")
    e = _positive(modulus, "modulus")
    if not (math.isfinite(load_per_length) and load_per_length >= 0.0):
        raise SolverInputError(f"load_per_length: must be ≥ 0 N/m, got {load_per_length!r}")
    b = math.sqrt(4.0 * load_per_length * r / (math.pi * e))
    p0 = math.sqrt(load_per_length * e / (math.pi * r))
    return HertzContact(half_width=b, max_pressure=p0, mean_pressure=0.25 * math.pi * p0)


@dataclass(frozen=True)
class ContactGeometry:
    """Mean-point contact data of one flank behind :func:`reference_stress_factors`.

    Attributes
    ----------
    relative_radius : float, m
        R' of the normal-section virtual gears at the mean point.
    line_length : float, m
        L = b / cos β_b, the contact line across the face.
    modulus : float, Pa
        E* of the pair (both members of the design's material).
    """

    relative_radius: float
    line_length: float
    modulus: float


def _flank_geometry(design: Design, flank: Flank) -> tuple[BuiltinGeometry, float]:
    """The built-in LTCA geometry of ``flank`` and its normal pressure angle αₙ (rad)."""
    if flank not in FLANKS:
        raise SolverInputError(f"flank: must be one of {list(FLANKS)}, got {flank!r}")
    geo = design.geometry
    alpha_deg = (
        geo.normal_pressure_angle_drive_deg
        if flank == "drive"
        else geo.normal_pressure_angle_coast_deg
    )
    return ltca_geometry(design, flank=flank), math.radians(alpha_deg)


def _contact_geometry(design: Design, geom: BuiltinGeometry, alpha: float) -> ContactGeometry:
    rho_p, rho_g = (r * math.sin(alpha) for r in geom.virtual_pitch_radii)
    mat = design.material
    return ContactGeometry(
        relative_radius=rho_p * rho_g / (rho_p + rho_g),
        line_length=geom.face_width / math.cos(geom.base_spiral_angle),
        modulus=effective_modulus(
            mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus, mat.poisson_ratio
        ),
    )


def contact_geometry(design: Design, flank: Flank = "drive") -> ContactGeometry:
    """R', L and E* of the flank at the mean point, from the blank geometry (module docstring).

    Raises
    ------
    SolverInputError
        If ``flank`` is unknown or the blank geometry is inconsistent (from
        :func:`~solver.ltca.builtin.ltca_geometry`).
    """
    return _contact_geometry(design, *_flank_geometry(design, flank))


def reference_stress_factors(
    design: Design,
    member: Member,
    flank: Flank = "drive",
    *,
    form_factor: float = DEFAULT_FORM_FACTOR,
) -> StressFactors:
    """c_F and c_H of a member and flank from the simplified formulas of the module docstring.

    Parameters
    ----------
    design : Design
        Uses ``geometry``, ``frames``, ``teeth`` and ``material``.
    member : {"pinion", "gear"}
    flank : {"drive", "coast"}
    form_factor : float
        Y_FS = Y_F Y_S of the member (default :data:`DEFAULT_FORM_FACTOR`, unverified).

    Returns
    -------
    StressFactors
        No K_v inside: the force they multiply is the simulated dynamic tooth force.

    Raises
    ------
    SolverInputError
        For an unknown member or flank, a non-positive ``form_factor`` or an inconsistent blank.

    Examples
    --------
    >>> from solver.reference import reference_design
    >>> f = reference_stress_factors(reference_design(), "pinion")
    >>> round(f.bending), round(f.contact)
    (25809, 8434081)
    """
    if member not in MEMBERS:
        raise SolverInputError(f"member: must be one of {list(MEMBERS)}, got {member!r}")
    y_fs = _positive(form_factor, "form_factor")
    geom, alpha = _flank_geometry(design, flank)
    cg = _contact_geometry(design, geom, alpha)
    beta = (
        geom.pinion_spiral_angle
        if member == "pinion"
        else math.radians(design.geometry.gear_mean_spiral_angle_deg)
    )
    c_f = y_fs * math.cos(alpha) * math.cos(beta) / (geom.face_width * geom.mean_normal_module)
    c_h = math.sqrt(cg.modulus / (math.pi * cg.relative_radius * cg.line_length))
    return StressFactors(
        bending=c_f,
        contact=c_h,
        source=(
            f"simplified mean-point formulas (docs/durability.md): Y_FS={y_fs:g}, "
            f"R'={cg.relative_radius:.6g} m, L={cg.line_length:.6g} m"
        ),
    )


def root_stress(force: npt.ArrayLike, bending_factor: float) -> FloatArray:
    """σ_F = c_F F, Pa, shape of ``force`` (N); no K_v: the force is the dynamic one."""
    c = _positive(bending_factor, "bending_factor")
    out: FloatArray = c * np.asarray(force, dtype=np.float64)
    return out


def contact_stress(force: npt.ArrayLike, contact_factor: float) -> FloatArray:
    """σ_H = c_H √F, Pa, shape of ``force`` (N ≥ 0); no K_v: the force is the dynamic one.

    Raises
    ------
    SolverInputError
        If a force is negative (split a history into its flanks first).
    """
    c = _positive(contact_factor, "contact_factor")
    f = np.asarray(force, dtype=np.float64)
    if np.any(f < 0.0):
        raise SolverInputError("force: contact stress needs forces ≥ 0 on the flank")
    out: FloatArray = c * np.sqrt(f)
    return out


def stress_spectrum(forces: CycleSpectrum, factors: StressFactors, mode: Mode) -> CycleSpectrum:
    """The stress cycles (Pa) of a force spectrum (N): σ_F = c_F F or σ_H = c_H √F per reversal.

    Exact for both laws, which are monotone (:meth:`CycleSpectrum.mapped`).
    """
    if mode not in MODES:
        raise SolverInputError(f"mode: must be one of {list(MODES)}, got {mode!r}")
    c = factors.factor(mode)
    if mode == "bending":
        return forces.mapped(lambda f: root_stress(f, c), "Pa")
    return forces.mapped(lambda f: contact_stress(f, c), "Pa")
