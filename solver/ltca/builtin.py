"""Built-in LTCA: contact cells from a design's blank geometry, ease-off and torque.

For users without a commercial LTCA program, :func:`generate_ltca` builds an :class:`LtcaData`
(the in-memory contract of :mod:`solver.ltca.data`) from ``design.geometry``, ``design.frames``,
``design.ease_off``, ``design.material`` and ``design.teeth``. The model is a virtual helical gear
in the plane of action at the mean point P (docs/formulation.md §2.5, extended):

1. P lies on the gear mean pitch circle and at ``pinion_mean_pitch_radius`` from the pinion axis;
   the remaining freedom is closed by a rule (``mean_point``): the nominal normal is conjugate at
   P (default; reproduces the reference construction of docs/formulation.md §6.2) or the pitch
   surfaces are tangent at P.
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

The blank geometry (steps 1 to 3, the contact ratios and the stiffness: :func:`ltca_geometry`,
:class:`BuiltinGeometry`) is in :mod:`solver.ltca.builtin_geometry` and re-exported here; this
module generates the contact cells, shares the load (steps 4 to 6) and holds the diagnostics
(:func:`load_case_summary`).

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

import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq

from solver.design import Design
from solver.errors import SolverInputError
from solver.ltca.builtin_geometry import (
    DEFAULT_DEPTH_IN_MODULES,
    ISO_C_B,
    ISO_C_M,
    ISO_C_R,
    ISO_Q_C1,
    ISO_Q_C2,
    ISO_Q_C3,
    ISO_REFERENCE_MODULUS,
    MAX_CONJUGACY_CORRECTION_DEG,
    MEAN_POINT_SCAN,
    N_PER_MM_UM,
    OFFSET_TOLERANCE,
    PARALLEL_AXES,
    ROLLING_VELOCITY,
    SHAFT_ANGLE_TOLERANCE_DEG,
    SOLVE_RTOL,
    BuiltinGeometry,
    Flank,
    MeanPointRule,
    PressureComponent,
    _blank,
    _check_conjugacy_correction,
    _choice,
    _conjugate,
    _pressure_angle,
    ltca_geometry,
)
from solver.ltca.data import COAST, DRIVE, ContactCells, LtcaData, LtcaLoadCase, LtcaSource
from solver.vocabulary import ContactLaw

__all__ = [
    "DEFAULT_DEPTH_IN_MODULES",
    "DEFAULT_HERTZ_REFERENCE_APPROACH",
    "ISO_C_B",
    "ISO_C_M",
    "ISO_C_R",
    "ISO_Q_C1",
    "ISO_Q_C2",
    "ISO_Q_C3",
    "ISO_REFERENCE_MODULUS",
    "MAX_CONJUGACY_CORRECTION_DEG",
    "MEAN_POINT_SCAN",
    "MIN_CURVATURE_RADIUS_MODULES",
    "MIN_ROLLS",
    "MIN_SEGMENT_FRACTION",
    "N_PER_MM_UM",
    "OFFSET_TOLERANCE",
    "PARALLEL_AXES",
    "ROLLING_VELOCITY",
    "SHAFT_ANGLE_TOLERANCE_DEG",
    "SOLVE_RTOL",
    "TOOL_NAME",
    "TOOL_VERSION",
    "BuiltinGeometry",
    "ContactLaw",
    "Flank",
    "LoadCaseSummary",
    "MeanPointRule",
    "PressureComponent",
    "generate_ltca",
    "load_case_summary",
    "ltca_geometry",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Default δ_ref of the hertz law, m: the cell approach at which power law and linear law give the
#: same force. 20 µm is close to the force-weighted mean cell approach of the reference design at
#: its nominal 300 N·m (23 µm), so both laws share the load alike near nominal torque.
DEFAULT_HERTZ_REFERENCE_APPROACH = 20e-6
#: Fewest roll angles per mesh cycle that still resolve the mesh-frequency harmonics.
MIN_ROLLS = 4
#: Floor on the virtual-gear radii of curvature, in modules, where the symmetric path of contact
#: reaches past a base circle (used only for the Hertz band width behind ``cells.area``).
MIN_CURVATURE_RADIUS_MODULES = 0.1
#: Clipped contact-line segments shorter than this fraction of the face width are not contact.
MIN_SEGMENT_FRACTION = 1e-9

TOOL_NAME = "hypodyn-builtin-ltca"
TOOL_VERSION = "1"


@dataclass(frozen=True)
class LoadCaseSummary:
    """Single-point diagnostics of one built-in LTCA load case (docs/formulation.md §2.1).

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
    flank: Flank = "drive" if load_case.pinion_torque > 0 else "coast"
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
