"""Blank geometry of the built-in LTCA: the virtual helical plane of action at the mean point.

:func:`ltca_geometry` derives, from a design's ``frames``, ``teeth``, ``geometry`` and
``material``, the mesh geometry that :func:`solver.ltca.builtin.generate_ltca` fills with contact
cells, as a :class:`BuiltinGeometry` (see ``docs/builtin-ltca.md`` for every assumption):

* the frames checked against the blank's shaft angle and hypoid offset;
* the mean point P on the gear mean pitch circle, at ``pinion_mean_pitch_radius`` from the pinion
  axis, closed by the ``mean_point`` rule (nominal normal conjugate at P, or pitch surfaces
  tangent at P);
* the nominal normal n₀ = ±cos αₙ (cos β t_g + sin β g) + sin αₙ m̂ and its conjugate projection
  n = normalize(n₀ − (n₀·ŵ) ŵ), with the limit on how far the projection may turn it;
* the contact zone in the plane of action (path of contact × pitch-cone generator), the base
  pitch, the normal-section virtual spur gears and the contact ratios ε_α and ε_β;
* the ISO 6336-1 single stiffness c' per unit contact-line length.

Global frame, SI units (m, N, rad, Pa); vectors have shape (3,), batches of points (n, 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq

from solver.design import Design
from solver.errors import SolverInputError
from solver.vocabulary import Flank

__all__ = [
    "DEFAULT_DEPTH_IN_MODULES",
    "ISO_C_B",
    "ISO_C_M",
    "ISO_C_R",
    "ISO_Q_C1",
    "ISO_Q_C2",
    "ISO_Q_C3",
    "ISO_REFERENCE_MODULUS",
    "MAX_CONJUGACY_CORRECTION_DEG",
    "MEAN_POINT_SCAN",
    "N_PER_MM_UM",
    "OFFSET_TOLERANCE",
    "PARALLEL_AXES",
    "ROLLING_VELOCITY",
    "SHAFT_ANGLE_TOLERANCE_DEG",
    "SOLVE_RTOL",
    "BuiltinGeometry",
    "Flank",
    "MeanPointRule",
    "PressureComponent",
    "ltca_geometry",
]

FloatArray = npt.NDArray[np.float64]

MeanPointRule = Literal["conjugate", "tangent"]
PressureComponent = Literal["toward_pinion", "toward_gear"]

#: ISO 6336-1 method B single stiffness: q' = C1 + C2/z_n1 + C3/z_n2 (zero profile shift), mm·µm/N.
ISO_Q_C1 = 0.04723
ISO_Q_C2 = 0.15551
ISO_Q_C3 = 0.25791
#: ISO 6336-1 C_M: measured-to-theoretical single stiffness for solid disc gears.
ISO_C_M = 0.8
#: ISO 6336-1 C_R (gear blank factor): 1 for solid blanks; C_B (basic rack factor): 1 for the
#: standard rack. Neither is known from the blank data, so both take their reference value.
ISO_C_R = 1.0
ISO_C_B = 1.0
#: Young's modulus of the steel the ISO coefficients were fitted for, Pa; c' scales with E/E_ref.
ISO_REFERENCE_MODULUS = 206e9
#: 1 N/(mm·µm) in N/m² (stiffness per unit length).
N_PER_MM_UM = 1e9
#: Default working depth in mean normal modules (full-depth teeth: 2 m_mn).
DEFAULT_DEPTH_IN_MODULES = 2.0
#: Frames versus blank: the shaft angle between Z_p and Z_g may differ from
#: ``geometry.shaft_angle_deg`` by this much (degrees) ...
SHAFT_ANGLE_TOLERANCE_DEG = 0.5
#: ... and the common-normal distance of the axes from ``geometry.hypoid_offset`` by this fraction
#: of the gear mean pitch radius (the blank data are rounded engineering values).
OFFSET_TOLERANCE = 0.02
#: |Z_g × Z_p| below which the axes count as parallel (no bevel or hypoid pair).
PARALLEL_AXES = 1e-9
#: Angular samples of the gear mean circle used to bracket the mean-point roots.
MEAN_POINT_SCAN = 1440
#: Largest angle, degrees, by which the conjugacy projection may turn n₀ at a cell; beyond it the
#: nominal normal is not a tooth normal of this pair and the geometry is inconsistent (the
#: reference design needs up to 14.7° at its zone corners).
MAX_CONJUGACY_CORRECTION_DEG = 30.0
#: |w| (m per rad of gear rotation) below which a point is rolling (no sliding): its normal is
#: conjugate whatever its direction, so the projection is skipped.
ROLLING_VELOCITY = 1e-12
#: Relative tolerance of the torque balance solve (brentq's smallest useful rtol is 4 eps).
SOLVE_RTOL = 4.0 * float(np.finfo(np.float64).eps)


@dataclass(frozen=True, eq=False)
class BuiltinGeometry:
    """Mesh geometry derived by the built-in LTCA (global frame, SI units, angles in rad).

    Attributes
    ----------
    flank : {"drive", "coast"}
        Flank the normals and contact lines belong to.
    mean_point_rule : {"conjugate", "tangent"}
        Rule that closed the mean point (see :func:`ltca_geometry`).
    mean_point : ndarray, shape (3,), m
        Mean contact point P, the centre of the contact zone.
    line_of_action : ndarray, shape (3,)
        Unit conjugate normal at P (force on the gear).
    nominal_normal : ndarray, shape (3,)
        n₀ before the conjugacy projection (constant over the zone).
    pitch_normal : ndarray, shape (3,)
        Gear pitch-cone normal m̂ at P (towards the pinion side).
    path_direction : ndarray, shape (3,)
        Unit direction of the path of contact (transverse part of n₀, oriented so that contact
        advances with pinion roll).
    face_direction : ndarray, shape (3,)
        Unit pitch-cone generator g at P (toe to heel), the face axis of the zone.
    contact_line_direction : ndarray, shape (3,)
        Unit direction of the contact lines, ⊥ n₀, in the plane of action.
    lambda_pz, lambda_gz : float, m
        Directional rotation radii at P (λ_gz/λ_pz = N_g/N_p).
    conjugacy_correction : float, rad
        Angle between n₀ and the conjugate normal at P (0 for the conjugate rule on drive).
    pitch_tangency_defect : float, rad
        Angle between the pinion circumferential direction and the gear pitch plane at P
        (0 for the tangent rule).
    shaft_angle, hypoid_offset : float, rad and m
        Shaft angle and axis offset as the frames give them.
    mean_normal_module : float, m
        m_mn = 2 r_gm cos β_g / N_g.
    working_depth : float, m
        ``geometry.working_depth`` or 2 m_mn.
    pinion_spiral_angle : float, rad
        β_p from the equal normal module, cos β_p = N_p m_mn / (2 r_pm).
    pinion_pitch_angle : float, rad
        δ_p of the pinion cone whose meridian is tangent to the gear pitch plane at P.
    base_spiral_angle : float, rad
        β_b, sin β_b = |n₀ · g| (= cos αₙ sin β_g).
    virtual_teeth : tuple of float
        (z_vn,p, z_vn,g) = z / (cos δ cos³ β), normal-section virtual spur gears.
    base_pitch : float, m
        Transverse base pitch along the path, p_bn / cos β_b, with p_bn = π m_mn cos αₙ.
    path_length : float, m
        Length of the contact zone along the path, ε_α × ``base_pitch``.
    face_width : float, m
        Width of the contact zone along the generator (``geometry.face_width``).
    contact_ratio_profile, contact_ratio_face, contact_ratio_total : float
        ε_α, ε_β and ε_α + ε_β (theoretical: every pair with a contact line in the zone).
    stiffness_per_length : float, N/m²
        c' along the normal per unit contact-line length.
    line_stiffness : float, N/m
        Stiffness of one contact line that spans the full face, c' F / cos β_b.
    virtual_pitch_radii : tuple of float, m
        Normal-section virtual pitch radii (pinion, gear), used for the Hertz curvature.
    """

    flank: Flank
    mean_point_rule: MeanPointRule
    mean_point: FloatArray
    line_of_action: FloatArray
    nominal_normal: FloatArray
    pitch_normal: FloatArray
    path_direction: FloatArray
    face_direction: FloatArray
    contact_line_direction: FloatArray
    lambda_pz: float
    lambda_gz: float
    conjugacy_correction: float
    pitch_tangency_defect: float
    shaft_angle: float
    hypoid_offset: float
    mean_normal_module: float
    working_depth: float
    pinion_spiral_angle: float
    pinion_pitch_angle: float
    base_spiral_angle: float
    virtual_teeth: tuple[float, float]
    base_pitch: float
    path_length: float
    face_width: float
    contact_ratio_profile: float
    contact_ratio_face: float
    contact_ratio_total: float
    stiffness_per_length: float
    line_stiffness: float
    virtual_pitch_radii: tuple[float, float]

    def __post_init__(self) -> None:
        for name in (
            "mean_point",
            "line_of_action",
            "nominal_normal",
            "pitch_normal",
            "path_direction",
            "face_direction",
            "contact_line_direction",
        ):
            arr = np.array(getattr(self, name), dtype=np.float64, copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)


# ---------------------------------------------------------------------------------------------
# Small vector helpers


def _unit(v: FloatArray) -> FloatArray:
    out: FloatArray = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return out


def _angle(a: FloatArray, b: FloatArray) -> float:
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


def _choice(value: str, allowed: object, name: str) -> None:
    options = get_args(allowed)
    if value not in options:
        raise SolverInputError(f"{name} must be one of {list(options)}, got {value!r}")


# ---------------------------------------------------------------------------------------------
# Blank geometry at a point of the gear mean circle


@dataclass(frozen=True, eq=False)
class _Blank:
    """Frames and blank data of a design as arrays (global frame); methods take ψ of shape (n,)."""

    origin_g: FloatArray
    axes_g: FloatArray
    origin_p: FloatArray
    z_p: FloatArray
    r_gm: float
    r_pm: float
    gamma: float
    beta: float
    ratio: float
    pressure_sign: float

    @property
    def z_g(self) -> FloatArray:
        out: FloatArray = self.axes_g[:, 2]
        return out

    def radial(self, psi: FloatArray) -> FloatArray:
        """Gear radial unit vectors e_r at angles ψ from X_g, shape (n, 3)."""
        out: FloatArray = (
            np.cos(psi)[:, None] * self.axes_g[:, 0] + np.sin(psi)[:, None] * self.axes_g[:, 1]
        )
        return out

    def point(self, psi: FloatArray, z: FloatArray) -> FloatArray:
        """Points of the gear mean circle at angles ψ and heights z along Z_g, (n, 3), m."""
        out: FloatArray = self.origin_g + self.r_gm * self.radial(psi) + z[:, None] * self.z_g
        return out

    def triad(self, psi: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(t_g, g, m̂), each (n, 3): circumferential tangent, pitch-cone generator and normal."""
        e_r = self.radial(psi)
        t_g = np.cross(self.z_g, e_r)
        g = math.sin(self.gamma) * e_r - math.cos(self.gamma) * self.z_g
        m = math.cos(self.gamma) * e_r + math.sin(self.gamma) * self.z_g
        return t_g, g, m

    def nominal_normal(self, psi: FloatArray, alpha: float, flank_sign: float) -> FloatArray:
        """n₀ = f cos α (cos β t_g + sin β g) ± sin α m̂ (f = +1 drive, −1 coast), (n, 3)."""
        t_g, g, m = self.triad(psi)
        spiral = math.cos(self.beta) * t_g + math.sin(self.beta) * g
        out: FloatArray = (
            flank_sign * math.cos(alpha) * spiral + self.pressure_sign * math.sin(alpha) * m
        )
        return out

    def relative_velocity(self, r: FloatArray) -> FloatArray:
        """w = Z_g × (r − O_g) − (N_g/N_p) Z_p × (r − O_p), shape like r (m per rad of gear)."""
        out: FloatArray = np.cross(self.z_g, r - self.origin_g) - self.ratio * np.cross(
            self.z_p, r - self.origin_p
        )
        return out

    def pinion_radial(self, r: FloatArray) -> FloatArray:
        """Vectors ρ from the pinion axis to the points r, ⊥ Z_p, (n, 3), m."""
        d = r - self.origin_p
        out: FloatArray = d - (d @ self.z_p)[:, None] * self.z_p
        return out

    def pinion_tangent(self, r: FloatArray) -> FloatArray:
        """Pinion circumferential unit vectors Z_p × ρ̂ at the points r, (n, 3)."""
        out: FloatArray = np.cross(self.z_p, _unit(self.pinion_radial(r)))
        return out

    def heights(self, psi: FloatArray) -> FloatArray:
        """Heights z, shape (n, 2) ascending (NaN if none), where the mean-circle point at ψ is
        r_pm from the pinion axis: a quadratic in z."""
        c = self.origin_g + self.r_gm * self.radial(psi) - self.origin_p
        zz = float(self.z_g @ self.z_p)
        cz = c @ self.z_p
        a = 1.0 - zz * zz
        b = 2.0 * (c @ self.z_g - cz * zz)
        q = np.sum(c * c, axis=1) - cz * cz - self.r_pm**2
        disc = b * b - 4.0 * a * q
        root = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        out: FloatArray = np.stack([(-b - root) / (2.0 * a), (-b + root) / (2.0 * a)], axis=1)
        return out


def _blank(design: Design, pressure_component: PressureComponent) -> _Blank:
    geo = design.geometry
    return _Blank(
        origin_g=design.frames.gear.origin_array,
        axes_g=design.frames.gear.axes,
        origin_p=design.frames.pinion.origin_array,
        z_p=design.frames.pinion.axes[:, 2],
        r_gm=geo.gear_mean_pitch_radius,
        r_pm=geo.pinion_mean_pitch_radius,
        gamma=math.radians(geo.gear_pitch_angle_deg),
        beta=math.radians(geo.gear_mean_spiral_angle_deg),
        ratio=design.ratio,
        pressure_sign=1.0 if pressure_component == "toward_pinion" else -1.0,
    )


def _frame_shaft_angle_and_offset(blank: _Blank) -> tuple[float, float]:
    """Shaft angle (rad) and common-normal distance (m) of the pinion and gear axes."""
    z_g, z_p = blank.z_g, blank.z_p
    angle = _angle(z_p, z_g)
    d = blank.origin_p - blank.origin_g
    cross = np.cross(z_g, z_p)
    if np.linalg.norm(cross) < PARALLEL_AXES:
        raise SolverInputError(
            "frames: the pinion and gear spin axes are parallel; "
            "a hypoid or bevel pair needs a shaft angle > 0"
        )
    return angle, abs(float(np.dot(d, _unit(cross))))


def _check_frames(design: Design, blank: _Blank) -> tuple[float, float]:
    angle, offset = _frame_shaft_angle_and_offset(blank)
    geo = design.geometry
    if abs(math.degrees(angle) - geo.shaft_angle_deg) > SHAFT_ANGLE_TOLERANCE_DEG:
        raise SolverInputError(
            f"geometry.shaft_angle_deg = {geo.shaft_angle_deg:g} disagrees with the frames: the "
            f"angle between frames.pinion.z and frames.gear.z is {math.degrees(angle):.3f}°"
        )
    if abs(offset - geo.hypoid_offset) > OFFSET_TOLERANCE * geo.gear_mean_pitch_radius:
        raise SolverInputError(
            f"geometry.hypoid_offset = {geo.hypoid_offset:g} m disagrees with the frames: the "
            f"pinion and gear axes of frames.pinion / frames.gear are {offset:.6g} m apart"
        )
    return angle, offset


# ---------------------------------------------------------------------------------------------
# Mean point


def _residual(
    blank: _Blank,
    rule: MeanPointRule,
    alpha: float,
    flank_sign: float,
    psi: FloatArray,
    z: FloatArray,
) -> FloatArray:
    """Closure residual at mean-circle points (ψ, z), shape (n,).

    ``conjugate``: n₀ · w / r_gm (not normalized by |w|, so that a rolling pitch point, w = 0,
    of a spiral-bevel pair is a simple root); ``tangent``: m̂ · (Z_p × ρ̂).
    """
    r = blank.point(psi, z)
    if rule == "conjugate":
        n0 = blank.nominal_normal(psi, alpha, flank_sign)
        out: FloatArray = np.sum(n0 * blank.relative_velocity(r), axis=1) / blank.r_gm
        return out
    out = np.sum(blank.triad(psi)[2] * blank.pinion_tangent(r), axis=1)
    return out


def _tangency_defect(blank: _Blank, psi: float, z: float) -> float:
    """Angle between the pinion circumferential direction and the gear pitch plane, rad."""
    r = blank.point(np.array([psi]), np.array([z]))
    m_hat = blank.triad(np.array([psi]))[2]
    return math.asin(min(1.0, abs(float(np.sum(m_hat * blank.pinion_tangent(r))))))


def _mean_point_candidates(
    blank: _Blank, rule: MeanPointRule, alpha: float, flank_sign: float
) -> list[tuple[float, float]]:
    """All roots (ψ, z) of the closure residual where the pinion faces the gear's tooth side."""
    psis = np.linspace(-math.pi, math.pi, MEAN_POINT_SCAN + 1)
    heights = blank.heights(psis)
    found: list[tuple[float, float]] = []
    for branch in (0, 1):

        def f(psi: float, branch: int = branch) -> float:
            one = np.array([psi])
            return float(
                _residual(blank, rule, alpha, flank_sign, one, blank.heights(one)[:, branch])[0]
            )

        vals = _residual(blank, rule, alpha, flank_sign, psis, heights[:, branch])
        for i in np.flatnonzero(vals[:-1] * vals[1:] <= 0.0):  # NaN compares False
            psi = (
                float(psis[i])
                if vals[i] == 0.0
                else float(psis[i + 1])
                if vals[i + 1] == 0.0
                else float(brentq(f, psis[i], psis[i + 1], xtol=1e-15, rtol=SOLVE_RTOL))
            )
            z = float(blank.heights(np.array([psi]))[0, branch])
            r = blank.point(np.array([psi]), np.array([z]))
            faces = float(np.sum(blank.pinion_radial(r) * blank.triad(np.array([psi]))[2])) < 0.0
            if faces and all(abs(psi - p) > 1e-9 or abs(z - q) > 1e-12 for p, q in found):
                found.append((psi, z))
    return found


def _mean_point(
    design: Design, blank: _Blank, rule: MeanPointRule, flank: Flank
) -> tuple[float, float]:
    """(ψ, z) of the mean point; SolverInputError naming the geometry fields if none exists."""
    found = _mean_point_candidates(
        blank, rule, _pressure_angle(design, flank), 1.0 if flank == "drive" else -1.0
    )
    if not found:
        what = (
            f"where the nominal {flank} normal (normal_pressure_angle_{flank}_deg, "
            "gear_mean_spiral_angle_deg, gear_pitch_angle_deg) is conjugate"
            if rule == "conjugate"
            else "where the pitch surfaces are tangent"
        )
        raise SolverInputError(
            "no mean contact point: no point of the gear mean circle (geometry."
            f"gear_mean_pitch_radius = {blank.r_gm:g} m) lies at geometry."
            f"pinion_mean_pitch_radius = {blank.r_pm:g} m from the pinion axis (frames.pinion) "
            f"on the tooth side of the gear pitch cone {what}; check the radii and frames"
        )
    if rule == "conjugate":  # the conjugate point nearest to pitch-surface tangency
        return min(found, key=lambda c: _tangency_defect(blank, *c))

    def distance(c: tuple[float, float]) -> float:
        r = blank.point(np.array([c[0]]), np.array([c[1]]))[0]
        return float(np.linalg.norm(r - blank.origin_p))

    return min(found, key=distance)


# ---------------------------------------------------------------------------------------------
# Virtual gears, contact ratios and stiffness


def _mean_normal_module(design: Design) -> float:
    geo = design.geometry
    beta = math.radians(geo.gear_mean_spiral_angle_deg)
    return 2.0 * geo.gear_mean_pitch_radius * math.cos(beta) / design.teeth.gear


def _pinion_spiral_angle(design: Design, m_mn: float) -> float:
    cos_bp = design.teeth.pinion * m_mn / (2.0 * design.geometry.pinion_mean_pitch_radius)
    if cos_bp > 1.0:
        raise SolverInputError(
            f"geometry.pinion_mean_pitch_radius = {design.geometry.pinion_mean_pitch_radius:g} m "
            f"is too small for the mean normal module {m_mn:.6g} m (from gear_mean_pitch_radius, "
            f"gear_mean_spiral_angle_deg, teeth.gear): N_p m_mn / (2 r_pm) = {cos_bp:.4f} > 1"
        )
    return math.acos(cos_bp)


def _profile_contact_ratio(
    z_v: tuple[float, float], m_mn: float, depth: float, alpha: float
) -> tuple[float, tuple[float, float]]:
    """ε_α of the normal-section virtual spur pair (equal addenda depth/2), and its pitch radii."""
    r_v = (0.5 * z_v[0] * m_mn, 0.5 * z_v[1] * m_mn)
    path = -(r_v[0] + r_v[1]) * math.sin(alpha)
    for r in r_v:
        r_a, r_b = r + 0.5 * depth, r * math.cos(alpha)
        path += math.sqrt(r_a * r_a - r_b * r_b)
    return path / (math.pi * m_mn * math.cos(alpha)), r_v


def _stiffness_per_length(design: Design, z_v: tuple[float, float], beta: float) -> float:
    """ISO 6336-1 single stiffness c' = c'_th C_M C_R C_B cos β (E/206 GPa), N/m²."""
    q = ISO_Q_C1 + ISO_Q_C2 / z_v[0] + ISO_Q_C3 / z_v[1]
    c_th = 1.0 / q
    scale = design.material.youngs_modulus / ISO_REFERENCE_MODULUS
    return c_th * ISO_C_M * ISO_C_R * ISO_C_B * math.cos(beta) * scale * N_PER_MM_UM


def ltca_geometry(
    design: Design,
    *,
    flank: Flank = "drive",
    mean_point: MeanPointRule = "conjugate",
    pressure_component: PressureComponent = "toward_pinion",
) -> BuiltinGeometry:
    """Mesh geometry of the built-in LTCA: mean point, line of action, contact zone, stiffness.

    Parameters
    ----------
    design : Design
        Uses ``frames``, ``teeth``, ``geometry`` and ``material``.
    flank : {"drive", "coast"}
        Flank of the normals and contact lines (its normal pressure angle is used).
    mean_point : {"conjugate", "tangent"}
        Rule closing the mean point P on the curve {on the gear mean pitch circle, at r_pm from
        the pinion axis}: ``"conjugate"`` takes the point where the flank's nominal normal n₀
        satisfies the law of gearing, n₀ · w = 0 (the construction of docs/formulation.md §6.2;
        of the conjugate points on the tooth side, the one nearest to pitch-surface tangency), so
        drive and coast may have different mean points; ``"tangent"`` takes the point where the
        pitch surfaces are tangent, m̂ ⊥ Z_p × ρ̂ (of those, the one nearest the pinion frame
        origin), the same for both flanks.
    pressure_component : {"toward_pinion", "toward_gear"}
        Sign of the sin αₙ m̂ term of the force on the gear. ``"toward_pinion"`` (+m̂) is the
        reference construction of docs/formulation.md §6.2 and reproduces its line of action;
        ``"toward_gear"`` (−m̂) is the separating force of a compressive flank contact (see
        docs/builtin-ltca.md, "Sign of the pressure component").

    Returns
    -------
    BuiltinGeometry

    Raises
    ------
    SolverInputError
        If the frames disagree with ``geometry.shaft_angle_deg`` / ``geometry.hypoid_offset``,
        the pinion radius is too small for the normal module, no mean point exists, or n₀ is
        more than ``MAX_CONJUGACY_CORRECTION_DEG`` from conjugate at P; the message names the
        fields.

    Examples
    --------
    >>> from solver.reference import reference_design
    >>> g = ltca_geometry(reference_design())
    >>> round(g.contact_ratio_profile, 3), round(g.contact_ratio_face, 3)
    (1.75, 1.351)
    >>> round(g.lambda_gz / g.lambda_pz, 6)
    3.727273
    """
    _choice(flank, Flank, "flank")
    _choice(mean_point, MeanPointRule, "mean_point")
    _choice(pressure_component, PressureComponent, "pressure_component")
    geo = design.geometry
    blank = _blank(design, pressure_component)
    shaft_angle, offset = _check_frames(design, blank)
    m_mn = _mean_normal_module(design)
    beta_p = _pinion_spiral_angle(design, m_mn)
    psi, z = _mean_point(design, blank, mean_point, flank)
    one_psi = np.array([psi])
    p = blank.point(one_psi, np.array([z]))[0]
    flank_sign = 1.0 if flank == "drive" else -1.0
    alpha = _pressure_angle(design, flank)
    g, m_hat = (v[0] for v in blank.triad(one_psi)[1:])
    n0 = blank.nominal_normal(one_psi, alpha, flank_sign)[0]
    n_p = _conjugate(n0[None, :], blank.relative_velocity(p[None, :]))[0]
    _check_conjugacy_correction(_angle(n0, n_p), flank, "at the mean point")

    rho_hat = _unit(blank.pinion_radial(p[None, :])[0])
    delta_p = math.atan2(abs(float(m_hat @ blank.z_p)), abs(float(m_hat @ rho_hat)))
    z_v = (
        design.teeth.pinion / (math.cos(delta_p) * math.cos(beta_p) ** 3),
        design.teeth.gear / (math.cos(blank.gamma) * math.cos(blank.beta) ** 3),
    )
    depth = geo.working_depth if geo.working_depth is not None else DEFAULT_DEPTH_IN_MODULES * m_mn
    eps_a, r_v = _profile_contact_ratio(z_v, m_mn, depth, alpha)
    if not eps_a > 0.0:
        raise SolverInputError(f"geometry.working_depth = {depth:g} m gives no path of contact")
    eps_b = geo.face_width * math.sin(blank.beta) / (math.pi * m_mn)

    sin_bb = float(n0 @ g)
    beta_b = math.asin(min(1.0, abs(sin_bb)))
    t_loa = _unit(n0 - sin_bb * g)
    v_pinion = np.cross(blank.z_p, p - blank.origin_p)
    path = t_loa if float(t_loa @ v_pinion) >= 0.0 else -t_loa
    line = _unit(g - sin_bb * n0)
    base_pitch = math.pi * m_mn * math.cos(alpha) / math.cos(beta_b)
    c_prime = _stiffness_per_length(design, z_v, blank.beta)
    lam_p = float(n_p @ np.cross(blank.z_p, p - blank.origin_p))
    lam_g = float(n_p @ np.cross(blank.z_g, p - blank.origin_g))
    return BuiltinGeometry(
        flank=flank,
        mean_point_rule=mean_point,
        mean_point=p,
        line_of_action=n_p,
        nominal_normal=n0,
        pitch_normal=m_hat,
        path_direction=path,
        face_direction=g,
        contact_line_direction=line,
        lambda_pz=lam_p,
        lambda_gz=lam_g,
        conjugacy_correction=_angle(n0, n_p),
        pitch_tangency_defect=_tangency_defect(blank, psi, z),
        shaft_angle=shaft_angle,
        hypoid_offset=offset,
        mean_normal_module=m_mn,
        working_depth=depth,
        pinion_spiral_angle=beta_p,
        pinion_pitch_angle=delta_p,
        base_spiral_angle=beta_b,
        virtual_teeth=z_v,
        base_pitch=base_pitch,
        path_length=eps_a * base_pitch,
        face_width=geo.face_width,
        contact_ratio_profile=eps_a,
        contact_ratio_face=eps_b,
        contact_ratio_total=eps_a + eps_b,
        stiffness_per_length=c_prime,
        line_stiffness=c_prime * geo.face_width / math.cos(beta_b),
        virtual_pitch_radii=r_v,
    )


def _conjugate(n0: FloatArray, w: FloatArray) -> FloatArray:
    """normalize(n₀ − (n₀·ŵ) ŵ), row-wise; shapes (n, 3).

    Where |w| < ``ROLLING_VELOCITY`` (a rolling point of a spiral-bevel pair: every normal is
    conjugate there) n₀ is kept.
    """
    size = np.linalg.norm(w, axis=1, keepdims=True)
    w_hat = np.divide(w, size, out=np.zeros_like(w), where=size > ROLLING_VELOCITY)
    return _unit(n0 - np.sum(n0 * w_hat, axis=1, keepdims=True) * w_hat)


def _check_conjugacy_correction(angle: float, flank: Flank, where: str) -> None:
    """SolverInputError if the conjugacy projection turned n₀ by more than the limit (rad)."""
    if math.degrees(angle) > MAX_CONJUGACY_CORRECTION_DEG:
        raise SolverInputError(
            f"the nominal {flank} normal is {math.degrees(angle):.1f}° from conjugate {where} "
            f"(limit {MAX_CONJUGACY_CORRECTION_DEG:g}°): the blank geometry (pressure and spiral "
            "angles, pitch angle and radii) and the frames do not describe a conjugate pair "
            "there; try the other mean_point rule"
        )


def _pressure_angle(design: Design, flank: Flank) -> float:
    geo = design.geometry
    return math.radians(
        geo.normal_pressure_angle_drive_deg
        if flank == "drive"
        else geo.normal_pressure_angle_coast_deg
    )
