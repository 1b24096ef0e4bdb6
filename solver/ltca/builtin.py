"""Built-in LTCA: contact cells from a design's blank geometry, ease-off and torque.

For users without a commercial LTCA program, :func:`generate_ltca` builds an :class:`LtcaData`
(the in-memory contract of :mod:`solver.ltca.data`) from ``design.geometry``, ``design.frames``,
``design.ease_off``, ``design.material`` and ``design.teeth``. The model is a virtual helical gear
in the plane of action at the mean point P (physics.md §2.5, extended):

1. P lies on the gear mean pitch circle and at ``pinion_mean_pitch_radius`` from the pinion axis;
   the remaining freedom is closed by a rule (``mean_point``): the nominal normal is conjugate at
   P (default; reproduces the reference construction of physics.md §6.2) or the pitch surfaces
   are tangent at P.
2. The nominal normal is n₀ = ±cos αₙ (cos β t_g + sin β g) + sin αₙ m̂ (drive +, coast −;
   the sign of the m̂ term is ``pressure_component``); each cell normal is n₀ made exactly
   conjugate, n = normalize(n₀ − (n₀·ŵ) ŵ), so that λ_gz/λ_pz = N_g/N_p per cell to round-off.
3. Contact lines (⊥ n₀) lie in the plane of action spanned by the path of contact and the
   pitch-cone generator; they are one transverse base pitch apart and advance one base pitch per
   pinion pitch across a rectangle ε_α base pitches long and one face width wide, with ε_α from
   virtual (Tredgold) gears in the normal section and ε_β = F sin β / (π m_mn).
4. Ease-off: separation g = a_u ξ̂² + a_s η̂² over the rectangle (normalized coordinates).
5. Stiffness per unit contact-line length from ISO 6336-1 (single stiffness c'); cell force
   f = k max(δ, 0) (linear) or k δ_ref (max(δ, 0)/δ_ref)^γ (hertz), δ = λ_pz Δθ_p − g.
6. Per roll angle, Σ fᵢ λ_pz,i = T_p is solved for the pinion-referred loaded TE Δθ_p.

SI units throughout (m, N, rad, Pa); see ``docs/builtin-ltca.md`` for every assumption and limit.

Examples
--------
>>> from solver.reference import reference_design
>>> geom = ltca_geometry(reference_design())
>>> [round(float(x) * 1e3, 2) for x in geom.mean_point]
[91.1, 12.87, 20.02]
>>> data = generate_ltca(reference_design(), [50.0, 300.0])
>>> [lc.pinion_torque for lc in data.load_cases]
[50.0, 300.0]
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq

from solver.design import Design
from solver.errors import SolverInputError
from solver.ltca.data import COAST, DRIVE, ContactCells, LtcaData, LtcaLoadCase, LtcaSource

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

Flank = Literal["drive", "coast"]
ContactLaw = Literal["linear", "hertz"]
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
#: Default δ_ref of the hertz law, m: the cell approach at which power law and linear law give the
#: same force. 20 µm is close to the force-weighted mean cell approach of the reference design at
#: its nominal 300 N·m (23 µm), so both laws share the load alike near nominal torque.
DEFAULT_HERTZ_REFERENCE_APPROACH = 20e-6
#: Fewest roll angles per mesh cycle that still resolve the mesh-frequency harmonics.
MIN_ROLLS = 4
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
#: Floor on the virtual-gear radii of curvature, in modules, where the symmetric path of contact
#: reaches past a base circle (used only for the Hertz band width behind ``cells.area``).
MIN_CURVATURE_RADIUS_MODULES = 0.1
#: |w| (m per rad of gear rotation) below which a point is rolling (no sliding): its normal is
#: conjugate whatever its direction, so the projection is skipped.
ROLLING_VELOCITY = 1e-12
#: Clipped contact-line segments shorter than this fraction of the face width are not contact.
MIN_SEGMENT_FRACTION = 1e-9
#: Relative tolerance of the torque balance solve (brentq's smallest useful rtol is 4 eps).
SOLVE_RTOL = 4.0 * float(np.finfo(np.float64).eps)

TOOL_NAME = "hypodyn-builtin-ltca"
TOOL_VERSION = "1"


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


@dataclass(frozen=True)
class LoadCaseSummary:
    """Single-point diagnostics of one built-in LTCA load case (physics.md §2.1).

    Attributes
    ----------
    pinion_torque : float, N·m
        Signed pinion torque of the load case.
    pairs_in_contact : float
        Mean over the roll angles of the number of pairs carrying force.
    contact_ratio : float
        Force-weighted loaded contact ratio: the mean over roll angles of (Σⱼ Fⱼ)² / Σⱼ Fⱼ², with
        Fⱼ = Σ f over pair j (equals the pair count when the pairs share the load equally).
    stiffness_mean, stiffness_peak_to_peak : float, N/m
        Mean and peak-to-peak over the cycle of the single-point secant stiffness
        k = |F| / (e_L − e_0), e = λ_gz Δθ_g (≈ T_p / (λ_pz² (Δθ_p,L − Δθ_p,0))).
    te_peak_to_peak : float, rad
        Peak-to-peak loaded angular TE, gear-referred.
    compression_mean : float, m
        Cycle mean of the tooth compression along the line of action, e_L − e_0.
    pressure_max : float, Pa
        Largest cell pressure f / area (mean over the Hertz band).
    """

    pinion_torque: float
    pairs_in_contact: float
    contact_ratio: float
    stiffness_mean: float
    stiffness_peak_to_peak: float
    te_peak_to_peak: float
    compression_mean: float
    pressure_max: float


@dataclass(frozen=True, eq=False)
class _Cells:
    """Potential contact cells of all roll angles, independent of torque (sorted by roll)."""

    roll_index: IntArray
    pair: IntArray
    position: FloatArray
    normal: FloatArray
    lever: FloatArray  # s λ_pz > 0, m (s = +1 drive, −1 coast)
    gap: FloatArray  # ease-off separation g, m
    stiffness: FloatArray  # k = c' Δl, N/m
    length: FloatArray  # Δl, m
    curvature_radius: FloatArray  # relative radius R' of the Hertz line contact, m
    bounds: IntArray  # shape (n_roll + 1,): cells of roll k are bounds[k]:bounds[k+1]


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
        satisfies the law of gearing, n₀ · w = 0 (the construction of physics.md §6.2; of the
        conjugate points on the tooth side, the one nearest to pitch-surface tangency), so drive
        and coast may have different mean points; ``"tangent"`` takes the point where the pitch
        surfaces are tangent, m̂ ⊥ Z_p × ρ̂ (of those, the one nearest the pinion frame origin),
        the same for both flanks.
    pressure_component : {"toward_pinion", "toward_gear"}
        Sign of the sin αₙ m̂ term of the force on the gear. ``"toward_pinion"`` (+m̂) is the
        reference construction of physics.md §6.2 and reproduces its line of action;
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


# ---------------------------------------------------------------------------------------------
# Contact cells of the unloaded mesh


def _segments(geom: BuiltinGeometry, centre: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Clip contact lines through (ξ_c, 0) to the zone; arc-length bounds (s_lo, s_hi), m."""
    c_xi = float(np.dot(geom.contact_line_direction, geom.path_direction))
    c_eta = float(np.dot(geom.contact_line_direction, geom.face_direction))
    half_l, half_f = 0.5 * geom.path_length, 0.5 * geom.face_width
    lo = np.full(centre.shape, -half_f / c_eta)
    hi = np.full(centre.shape, half_f / c_eta)
    if abs(c_xi) > 1e-14:
        a, b = (-half_l - centre) / c_xi, (half_l - centre) / c_xi
        lo, hi = np.maximum(lo, np.minimum(a, b)), np.minimum(hi, np.maximum(a, b))
    else:  # straight teeth: the line spans the face while its centre is on the path
        inside = np.abs(centre) <= half_l
        lo, hi = np.where(inside, lo, 0.0), np.where(inside, hi, 0.0)
    return lo, hi


def _cell_grid(
    geom: BuiltinGeometry, roll_angles: FloatArray, mesh_pitch: float, cells_per_line: int
) -> tuple[IntArray, IntArray, FloatArray, FloatArray, FloatArray]:
    """(roll index, pair, ξ, η, Δl) of every potential cell, sorted by roll then pair."""
    u = roll_angles / mesh_pitch  # pitches rolled
    reach = 0.5 * geom.path_length + 0.5 * geom.face_width * math.tan(geom.base_spiral_angle)
    reach_pitches = reach / geom.base_pitch
    labels = np.arange(
        math.floor(u.min() - reach_pitches) - 1,
        math.ceil(u.max() + reach_pitches) + 2,
        dtype=np.int64,
    )
    centre = geom.base_pitch * (u[:, None] - labels[None, :])  # (n_roll, n_labels), m
    lo, hi = _segments(geom, centre)
    k_idx, j_idx = np.nonzero(hi - lo > MIN_SEGMENT_FRACTION * geom.face_width)
    frac = (np.arange(cells_per_line) + 0.5) / cells_per_line
    lo_c, hi_c = lo[k_idx, j_idx], hi[k_idx, j_idx]
    s = lo_c[:, None] + (hi_c - lo_c)[:, None] * frac[None, :]  # (n_seg, cells)
    c_xi = float(np.dot(geom.contact_line_direction, geom.path_direction))
    c_eta = float(np.dot(geom.contact_line_direction, geom.face_direction))
    xi = centre[k_idx, j_idx][:, None] + s * c_xi
    eta = s * c_eta
    dl = np.repeat((hi_c - lo_c) / cells_per_line, cells_per_line)
    return (
        np.repeat(k_idx, cells_per_line).astype(np.int64),
        np.repeat(labels[j_idx], cells_per_line),
        xi.ravel(),
        eta.ravel(),
        dl,
    )


def _curvature_radius(geom: BuiltinGeometry, xi: FloatArray, alpha: float) -> FloatArray:
    """Relative radius R' = ρ_p ρ_g / (ρ_p + ρ_g) of the normal-section virtual gears, m."""
    side = 1.0 if geom.flank == "drive" else -1.0  # drive: contact runs pinion root → tip
    xi_n = side * xi * math.cos(geom.base_spiral_angle)
    floor = MIN_CURVATURE_RADIUS_MODULES * geom.mean_normal_module
    rho_p = np.maximum(geom.virtual_pitch_radii[0] * math.sin(alpha) + xi_n, floor)
    rho_g = np.maximum(geom.virtual_pitch_radii[1] * math.sin(alpha) - xi_n, floor)
    out: FloatArray = rho_p * rho_g / (rho_p + rho_g)
    return out


def _build_cells(
    design: Design,
    geom: BuiltinGeometry,
    roll_angles: FloatArray,
    cells_per_line: int,
    pressure_component: PressureComponent,
) -> _Cells:
    blank = _blank(design, pressure_component)
    k_idx, pair, xi, eta, dl = _cell_grid(geom, roll_angles, design.mesh_pitch, cells_per_line)
    pos = (
        geom.mean_point[None, :]
        + xi[:, None] * geom.path_direction[None, :]
        + eta[:, None] * geom.face_direction[None, :]
    )
    n0 = np.broadcast_to(geom.nominal_normal, pos.shape)
    normal = _conjugate(n0, blank.relative_velocity(pos))
    turn = np.linalg.norm(np.cross(normal, geom.nominal_normal), axis=1)
    _check_conjugacy_correction(
        math.asin(min(1.0, float(turn.max()))), geom.flank, "over the contact zone"
    )
    side = 1.0 if geom.flank == "drive" else -1.0
    lever = side * np.sum(normal * np.cross(blank.z_p, pos - blank.origin_p), axis=1)
    if np.any(lever <= 0.0):
        raise SolverInputError(
            f"the {geom.flank} normal has the wrong sense about the pinion axis over part of the "
            "contact zone: check frames.pinion.z, frames.gear.z and geometry.face_width"
        )
    ease = design.ease_off
    gap = (
        ease.profile_crowning * (xi / (0.5 * geom.path_length)) ** 2
        + ease.lead_crowning * (eta / (0.5 * geom.face_width)) ** 2
    )
    alpha = _pressure_angle(design, geom.flank)
    bounds = np.searchsorted(k_idx, np.arange(roll_angles.size + 1)).astype(np.int64)
    return _Cells(
        roll_index=k_idx,
        pair=pair,
        position=pos,
        normal=normal,
        lever=lever,
        gap=gap,
        stiffness=geom.stiffness_per_length * dl,
        length=dl,
        curvature_radius=_curvature_radius(geom, xi, alpha),
        bounds=bounds,
    )


# ---------------------------------------------------------------------------------------------
# Load sharing


ForceLaw = Callable[[FloatArray, FloatArray], FloatArray]


def _force_law(law: ContactLaw, exponent: float, reference_approach: float) -> ForceLaw:
    """f(k, δ) for the chosen contact law (N, from N/m and m)."""
    if law == "linear":

        def linear(k: FloatArray, delta: FloatArray) -> FloatArray:
            out: FloatArray = k * np.maximum(delta, 0.0)
            return out

        return linear

    def hertz(k: FloatArray, delta: FloatArray) -> FloatArray:
        out: FloatArray = (
            k * reference_approach * (np.maximum(delta, 0.0) / reference_approach) ** exponent
        )
        return out

    return hertz


def _solve_roll(
    lever: FloatArray, gap: FloatArray, k: FloatArray, torque: float, law: ForceLaw
) -> float:
    """θ ≥ 0 with Σ f(k, λ θ − g) λ = torque (torque > 0, lever λ > 0), rad."""
    theta0 = float(np.min(gap / lever))

    def residual(theta: float) -> float:
        return float(np.sum(law(k, lever * theta - gap) * lever)) / torque - 1.0

    step = torque / float(np.sum(k * lever * lever))
    hi = theta0 + step
    while residual(hi) < 0.0:
        step *= 2.0
        hi = theta0 + step
    return float(brentq(residual, theta0, hi, xtol=1e-300, rtol=SOLVE_RTOL, maxiter=200))


def _load_case(
    cells: _Cells,
    design: Design,
    roll_angles: FloatArray,
    torque: float,
    law: ForceLaw,
    flank: Flank,
) -> LtcaLoadCase:
    side = 1.0 if flank == "drive" else -1.0
    n_roll = roll_angles.size
    to_gear = design.teeth.pinion / design.teeth.gear
    theta = np.empty(n_roll)
    for k in range(n_roll):
        sl = slice(cells.bounds[k], cells.bounds[k + 1])
        theta[k] = _solve_roll(cells.lever[sl], cells.gap[sl], cells.stiffness[sl], torque, law)
    force = law(cells.stiffness, cells.lever * theta[cells.roll_index] - cells.gap)
    on = force > 0.0
    pairs = np.unique(cells.pair[on])
    # Each pair's first touch (min g/λ over its cells), listed where the pair carries load.
    te0 = np.full((n_roll, pairs.size), np.inf)
    col = np.searchsorted(pairs, cells.pair[on])
    np.minimum.at(te0, (cells.roll_index[on], col), (cells.gap / cells.lever)[on])
    te0[np.isinf(te0)] = np.nan
    return LtcaLoadCase(
        pinion_torque=side * torque,
        roll_angles=roll_angles,
        te_loaded=side * to_gear * theta,
        pairs=pairs,
        te_unloaded=side * to_gear * te0,
        cells=ContactCells(
            roll_index=cells.roll_index[on],
            pair=cells.pair[on],
            flank=np.full(int(on.sum()), DRIVE if flank == "drive" else COAST),
            position=cells.position[on],
            normal=cells.normal[on],
            force=force[on],
            area=_hertz_area(design, force[on], cells.length[on], cells.curvature_radius[on]),
        ),
    )


def _hertz_area(
    design: Design, force: FloatArray, length: FloatArray, radius: FloatArray
) -> FloatArray:
    """Cell area Δl · 2 b_H of the Hertz line-contact band, b_H = √(4 w R' / (π E*)), m²."""
    mat = design.material
    e_star = mat.youngs_modulus / (2.0 * (1.0 - mat.poisson_ratio**2))
    half_width = np.sqrt(4.0 * (force / length) * radius / (math.pi * e_star))
    out: FloatArray = 2.0 * half_width * length
    return out


# ---------------------------------------------------------------------------------------------
# Entry point


def _check_options(
    pinion_torques: Sequence[float],
    n_roll: int,
    cells_per_line: int,
    contact_law: str,
    hertz_exponent: float,
    hertz_reference_approach: float,
    roll_phase: float,
) -> FloatArray:
    torques = np.asarray(pinion_torques, dtype=np.float64).ravel()
    if torques.size == 0:
        raise SolverInputError("pinion_torques must hold at least one torque")
    if not np.all(np.isfinite(torques)) or np.any(torques <= 0.0):
        raise SolverInputError(
            f"pinion_torques must be finite and > 0 N·m (magnitudes; use flank='coast' for the "
            f"coast side), got {torques.tolist()}"
        )
    if np.unique(torques).size != torques.size:
        raise SolverInputError(f"pinion_torques must be distinct, got {torques.tolist()}")
    counts = (("n_roll", n_roll, MIN_ROLLS), ("cells_per_line", cells_per_line, 1))
    for name, value, least in counts:
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise SolverInputError(f"{name} must be an integer ≥ {least}, got {value!r}")
    _choice(contact_law, ContactLaw, "contact_law")
    if not (math.isfinite(hertz_exponent) and 1.0 <= hertz_exponent <= 3.0):
        raise SolverInputError(f"hertz_exponent must be in [1, 3], got {hertz_exponent!r}")
    if not (math.isfinite(hertz_reference_approach) and hertz_reference_approach > 0.0):
        raise SolverInputError(
            f"hertz_reference_approach must be > 0 m, got {hertz_reference_approach!r}"
        )
    if not math.isfinite(roll_phase):
        raise SolverInputError(f"roll_phase must be finite, got {roll_phase!r}")
    return np.sort(torques)


def generate_ltca(
    design: Design,
    pinion_torques: Sequence[float],
    *,
    n_roll: int = 24,
    cells_per_line: int = 15,
    contact_law: ContactLaw = "linear",
    hertz_exponent: float = 1.5,
    hertz_reference_approach: float = DEFAULT_HERTZ_REFERENCE_APPROACH,
    flank: Flank = "drive",
    mean_point: MeanPointRule = "conjugate",
    pressure_component: PressureComponent = "toward_pinion",
    roll_phase: float = 0.0,
    source_notes: str = "",
) -> LtcaData:
    """Generate LTCA data from the design's blank geometry, ease-off and material.

    Parameters
    ----------
    design : Design
        Gear pair; uses ``frames``, ``teeth``, ``geometry``, ``ease_off`` and ``material``.
    pinion_torques : sequence of float, N·m
        Torque magnitudes, each > 0 and distinct; one load case each. On the coast flank the
        load cases carry the signed torque −|T| (physics convention of :mod:`solver.ltca.data`).
    n_roll : int
        Roll angles per mesh cycle (≥ 4): φ_k = ``roll_phase`` + k (2π/N_p)/n_roll.
    cells_per_line : int
        Cells per (clipped) contact line of each pair (≥ 1).
    contact_law : {"linear", "hertz"}
        Cell force f = k max(δ, 0), or f = k δ_ref (max(δ, 0)/δ_ref)^γ.
    hertz_exponent : float
        γ of the hertz law, in [1, 3] (1 reproduces the linear law).
    hertz_reference_approach : float, m
        δ_ref of the hertz law: the approach at which both laws give the same force.
    flank : {"drive", "coast"}
        Flank in contact.
    mean_point : {"conjugate", "tangent"}
        Mean-point rule, see :func:`ltca_geometry`.
    pressure_component : {"toward_pinion", "toward_gear"}
        Sign of the pressure term of the nominal normal, see :func:`ltca_geometry`.
    roll_phase : float, rad
        φ_0 of the roll grid; at φ = 0 the contact line of pair 0 passes through the mean point.
    source_notes : str
        Appended to the provenance notes.

    Returns
    -------
    LtcaData
        One load case per torque, ascending in signed torque. Only cells with f > 0 are
        listed, ``pairs`` are the pairs that carry load, and ``te_unloaded`` (each pair's first
        touch) is finite exactly where the pair carries load, as ``solver.ltca.format``
        requires. Cell ``area`` is the Hertz line-contact band, so force/area is the mean band
        pressure.

    Raises
    ------
    SolverInputError
        For invalid options (the message names the parameter) or an inconsistent geometry
        (the message names the design fields).
    """
    torques = _check_options(
        pinion_torques,
        n_roll,
        cells_per_line,
        contact_law,
        hertz_exponent,
        hertz_reference_approach,
        roll_phase,
    )
    geom = ltca_geometry(
        design, flank=flank, mean_point=mean_point, pressure_component=pressure_component
    )
    roll_angles = roll_phase + design.mesh_pitch * np.arange(n_roll) / n_roll
    cells = _build_cells(design, geom, roll_angles, cells_per_line, pressure_component)
    law = _force_law(contact_law, hertz_exponent, hertz_reference_approach)
    cases = [_load_case(cells, design, roll_angles, float(t), law, flank) for t in torques]
    cases.sort(key=lambda lc: lc.pinion_torque)
    law_text = (
        contact_law
        if contact_law == "linear"
        else f"hertz gamma={hertz_exponent:g} delta_ref={hertz_reference_approach:g} m"
    )
    notes = (
        f"virtual helical plane-of-action model; {flank} flank; {law_text}; "
        f"n_roll={n_roll}; cells_per_line={cells_per_line}; mean_point={mean_point}; "
        f"pressure_component={pressure_component}"
    )
    return LtcaData(
        teeth_pinion=design.teeth.pinion,
        teeth_gear=design.teeth.gear,
        load_cases=tuple(cases),
        source=LtcaSource(
            tool=TOOL_NAME,
            version=TOOL_VERSION,
            notes=f"{notes}; {source_notes}" if source_notes else notes,
        ),
    )


# ---------------------------------------------------------------------------------------------
# Diagnostics


def load_case_summary(design: Design, load_case: LtcaLoadCase) -> LoadCaseSummary:
    """Loaded contact ratio, single-point secant stiffness and TE of one load case.

    The single point is :func:`solver.synthesis.synthesize` (single-point model, default
    options) on this load case alone; its secant stiffness is k = |F| / (e_L − e_0) with e_0
    the first touch of any pair.

    Parameters
    ----------
    design : Design
        The design the load case was generated for (frames and tooth counts).
    load_case : LtcaLoadCase
        A load case with cells at every roll angle (cell areas for ``pressure_max``).

    Returns
    -------
    LoadCaseSummary
    """
    from solver.synthesis import SynthesisOptions, synthesize

    c = load_case.cells
    n_roll = load_case.n_roll
    flank: Literal["drive", "coast"] = "drive" if load_case.pinion_torque > 0 else "coast"
    single = synthesize(
        LtcaData(design.teeth.pinion, design.teeth.gear, (load_case,)),
        design,
        model="single",
        options=SynthesisOptions(flank=flank),
    )
    stiffness = single.stiffness_secant[:, 0]
    approach = single.te_loaded[:, 0] - single.te_unloaded[:, 0]  # e_L − e_0, m
    pair_force = np.zeros((n_roll, load_case.pairs.size))
    np.add.at(pair_force, (c.roll_index, np.searchsorted(load_case.pairs, c.pair)), c.force)
    weighted = pair_force.sum(axis=1) ** 2 / np.sum(pair_force**2, axis=1)
    pressure = c.force / c.area if c.area is not None else np.full(1, np.nan)
    return LoadCaseSummary(
        pinion_torque=load_case.pinion_torque,
        pairs_in_contact=float(np.mean(np.sum(pair_force > 0.0, axis=1))),
        contact_ratio=float(weighted.mean()),
        stiffness_mean=float(stiffness.mean()),
        stiffness_peak_to_peak=float(np.ptp(stiffness)),
        te_peak_to_peak=float(np.ptp(load_case.te_loaded)),
        compression_mean=float(np.mean(approach)),
        pressure_max=float(np.max(pressure)),
    )
