"""Mesh synthesis: LTCA contact cells → single-point and multi-point mesh parameters.

Implements docs/formulation.md §2.1–2.3 (seed paper eqs. 1–5): for each roll angle and each
interface (the whole mesh, or one tooth pair) the force F = Σ f_i n_i, line of action
L = F/|F|, moment M = Σ r_i × f_i n_i, a mesh point R (a single force drops one couple of the
wrench: which one is the closure), the directional vectors h_p, h_g, the translational TEs
e = λ_gz Δθ_g, and the mesh stiffness.

Modelling choices that change numbers are explicit options of :class:`SynthesisOptions`
(docs/formulation.md §8, docs/modelling-choices.md): per-pair or common unloaded TE, secant or
incremental stiffness, the closure, and the grazing-contact threshold.

References
----------
Wang Y., Lim T.C., Yang J., "Multi-Point Mesh Modeling and Nonlinear Multi-Body Dynamics of
Hypoid Geared System", SAE Int. J. Passeng. Cars – Mech. Syst. 6(2), 2013, SAE 2013-01-1895.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.errors import SolverInputError
from solver.geometry import directional_vector
from solver.ltca.data import COAST, DRIVE, LtcaData, LtcaLoadCase
from solver.mesh_params import MeshTable
from solver.vocabulary import (
    CLOSURES,
    FLANKS,
    MESH_MODELS,
    STIFFNESS_CHOICES,
    UNLOADED_TE_CHOICES,
    Closure,
    Flank,
    MeshModel,
    StiffnessDefinition,
    UnloadedTe,
)

FloatArray = npt.NDArray[np.float64]



@dataclass(frozen=True)
class SynthesisOptions:
    """Modelling choices of mesh synthesis.

    Attributes
    ----------
    unloaded_te : {"per_pair", "common"}
        ``per_pair`` (default, physically right): pair j's own unloaded TE, the separation at
        which it first touches. ``common``: the mesh's unloaded TE (minimum over pairs) for all.
    stiffness : {"secant", "incremental"}
        ``secant`` (default): k = |F| / (e_L − e_0), which reproduces the mean load exactly in a
        piecewise-linear backlash model. ``incremental``: ΔF / Δe_L between the load case and
        the next one in torque (needs two load cases on the same roll grid), for small-amplitude
        linearised analysis about a loaded state.
    closure : {"torque", "centroid", "origin"}
        Which couple a single force drops (see :func:`central_axis_point`). ``torque``
        (default) keeps the moments about both spin axes exactly, so T_p = F λ_pz holds at every
        roll angle and conjugate data keep λ_gz/λ_pz = N_g/N_p, the mean-torque balance and a
        true rigid drivetrain mode; it drops a couple normal to both axes (a bearing-moment
        error). ``centroid`` drops the smallest couple (along L, the wrench's central axis);
        it changes λ_pz, λ_gz by that couple's spin components (0.6 % in λ_gz/λ_pz for the
        reference design). ``origin`` is the central axis point nearest the global origin; it
        has the same directional vectors as ``centroid``. The closure changes the dynamics only
        through which couple is dropped, never through where R sits on its line of action.
    grazing : float
        Interfaces carrying less than ``grazing`` × the total mesh force at a roll angle are
        treated as out of contact (k = 0), since (e_L − e_0) → 0 makes k ill-conditioned.
    flank : {"drive", "coast"}
        Which flank's cells to synthesize.
    """

    unloaded_te: UnloadedTe = "per_pair"
    stiffness: StiffnessDefinition = "secant"
    closure: Closure = "torque"
    grazing: float = 1e-3
    flank: Flank = "drive"

    def __post_init__(self) -> None:
        for name, legal in (
            ("unloaded_te", UNLOADED_TE_CHOICES),
            ("stiffness", STIFFNESS_CHOICES),
            ("closure", CLOSURES),
            ("flank", FLANKS),
        ):
            value = getattr(self, name)
            if value not in legal:
                raise SolverInputError(f"{name} must be one of {list(legal)}, not {value!r}")
        if not 0.0 <= self.grazing < 0.5:
            raise SolverInputError(f"grazing must be in [0, 0.5), not {self.grazing!r}")


@dataclass(frozen=True, eq=False)
class Wrench:
    """Sums over groups of cells, shape (n_groups, …): what synthesis needs from the cells.

    Attributes
    ----------
    force : shape (n, 3), N — Σ f_i n_i
    moment : shape (n, 3), N·m — Σ r_i × f_i n_i about the global origin
    force_sum : shape (n,), N — Σ f_i (scalar sum, for the centroid)
    first_moment : shape (n, 3), N·m — Σ f_i r_i
    """

    force: FloatArray
    moment: FloatArray
    force_sum: FloatArray
    first_moment: FloatArray

    def __add__(self, other: Wrench) -> Wrench:
        return Wrench(
            self.force + other.force,
            self.moment + other.moment,
            self.force_sum + other.force_sum,
            self.first_moment + other.first_moment,
        )

    def total(self, axis: int) -> Wrench:
        """Sum over one axis of stacked groups."""
        return Wrench(
            *(
                a.sum(axis=axis)
                for a in (self.force, self.moment, self.force_sum, self.first_moment)
            )
        )


def cell_wrench(
    position: FloatArray,
    normal: FloatArray,
    force: FloatArray,
    group: npt.NDArray[np.int64],
    n_groups: int,
) -> Wrench:
    """Wrench sums of cells grouped by ``group`` (shape (n_cells,), values in [0, n_groups))."""
    fv = force[:, None] * normal

    def gsum(a: FloatArray) -> FloatArray:
        out = np.zeros((n_groups, *a.shape[1:]))
        np.add.at(out, group, a)
        return out

    return Wrench(
        gsum(fv), gsum(np.cross(position, fv)), gsum(force), gsum(force[:, None] * position)
    )


def dropped_couple_direction(
    force: FloatArray, spin_pinion: FloatArray, spin_gear: FloatArray
) -> FloatArray:
    """Direction w of the couple the torque-preserving closure drops, shape (n, 3).

    w ⊥ Z_p and w ⊥ Z_g, so the moments about both spin axes are kept: w = Z_p × Z_g for
    crossed or intersecting axes; for parallel axes, the part of F normal to the axis.
    """
    w = np.cross(spin_pinion, spin_gear)
    if np.linalg.norm(w) > 1e-6:
        return np.asarray(np.broadcast_to(w, force.shape), dtype=np.float64)
    z = spin_gear / np.linalg.norm(spin_gear)
    return np.asarray(force - np.outer(force @ z, z), dtype=np.float64)


def central_axis_point(
    w: Wrench, closure: str = "centroid", spin_axes: tuple[FloatArray, FloatArray] | None = None
) -> tuple[FloatArray, FloatArray]:
    """Mesh point R of each wrench and the fraction of the moment a single force drops.

    A single force F at R carries the moment R × F, which is ⊥ F, so a couple μ with
    μ·F = M·F must be dropped: R × F = M − μ. The closures choose μ and the point on the
    resulting line of action:

    ``centroid``: μ = (M·L) L (the smallest couple: R on the wrench's central axis), R the
    point of that axis nearest the force-weighted centroid c = Σ f r / Σ f.
    ``origin``: the same axis, R = F × M / |F|² (nearest the global origin).
    ``torque``: μ = α w with w ⊥ both spin axes (``spin_axes`` = (Z_p, Z_g)), so the moments
    about the pinion and gear axes, hence λ_pz |F| = T_p and λ_gz/λ_pz = N_g/N_p for conjugate
    cells, are kept exactly; R nearest c.

    Returns
    -------
    point : ndarray, shape (n, 3), m (zero where |F| = 0)
    rho : ndarray, shape (n,)
        |μ| / |M|, M about the global origin (0 where M = 0).

    Examples
    --------
    >>> import numpy as np
    >>> w = Wrench(np.array([[0., 0., 2.]]), np.array([[2., 0., 0.]]), np.array([2.]),
    ...            np.array([[0., -2., 0.]]))
    >>> p, rho = central_axis_point(w)
    >>> p.round(12).tolist(), rho.tolist()
    ([[0.0, 1.0, 0.0]], [0.0])
    """
    f2 = np.einsum("ij,ij->i", w.force, w.force)
    ok = f2 > 0
    safe_f2 = np.where(ok, f2, 1.0)
    m_dot_f = np.einsum("ij,ij->i", w.moment, w.force)
    if closure == "torque":
        if spin_axes is None:
            raise SolverInputError("closure 'torque' needs the spin axes (Z_p, Z_g)")
        d = dropped_couple_direction(w.force, *spin_axes)
        d_dot_f = np.einsum("ij,ij->i", d, w.force)
        alpha = np.divide(
            m_dot_f,
            d_dot_f,
            out=np.zeros_like(m_dot_f),
            where=np.abs(d_dot_f) > 1e-12 * np.sqrt(safe_f2),
        )
        couple = alpha[:, None] * d
    else:
        couple = (m_dot_f / safe_f2)[:, None] * w.force
    kept = w.moment - couple
    if closure == "origin":
        point = np.cross(w.force, kept) / safe_f2[:, None]
    else:
        c = w.first_moment / np.where(w.force_sum > 0, w.force_sum, 1.0)[:, None]
        point = c + np.cross(w.force, kept - np.cross(c, w.force)) / safe_f2[:, None]
    point[~ok] = 0.0
    m_norm = np.linalg.norm(w.moment, axis=1)
    rho = np.divide(
        np.linalg.norm(couple, axis=1), m_norm, out=np.zeros_like(m_norm), where=(m_norm > 0) & ok
    )
    return point, rho


def _select_case(ltca: LtcaData, pinion_torque: float | None) -> tuple[LtcaLoadCase, int]:
    if pinion_torque is None:
        if len(ltca.load_cases) != 1:
            have = ", ".join(f"{lc.pinion_torque:g}" for lc in ltca.load_cases)
            raise SolverInputError(
                f"pinion_torque must be given: the LTCA data has {len(ltca.load_cases)} load "
                f"cases ({have} N·m)"
            )
        return ltca.load_cases[0], 0
    try:
        lc = ltca.load_case(pinion_torque)
    except KeyError as err:
        raise SolverInputError(f"pinion_torque: {err.args[0]}") from None
    return lc, ltca.load_cases.index(lc)


@dataclass(frozen=True, eq=False)
class _Interfaces:
    """Per-(roll, interface) synthesis of one load case, before stiffness."""

    wrench: Wrench  # arrays shaped (n_roll, n_if, ...)
    point: FloatArray
    rho: FloatArray
    loa: FloatArray
    h_p: FloatArray
    h_g: FloatArray
    te_loaded: FloatArray
    te_unloaded: FloatArray
    pairs: npt.NDArray[np.int64]


def _interfaces(
    lc: LtcaLoadCase,
    design: Design,
    kind: str,
    opts: SynthesisOptions,
    pairs: npt.NDArray[np.int64],
) -> _Interfaces:
    flank_code = DRIVE if opts.flank == "drive" else COAST
    cells = lc.cells.select(lc.cells.flank == flank_code)
    n_roll = lc.n_roll
    if kind == "multi":
        n_if = pairs.shape[0]
        slot = np.searchsorted(pairs, cells.pair)
        if np.any(slot >= n_if) or np.any(pairs[np.minimum(slot, n_if - 1)] != cells.pair):
            raise SolverInputError("LTCA load cases disagree on the tooth pairs present")
    else:
        n_if, slot = 1, np.zeros(len(cells), dtype=np.int64)
    w = cell_wrench(
        cells.position, cells.normal, cells.force, cells.roll_index * n_if + slot, n_roll * n_if
    )
    axes = (design.frames.pinion.axes[:, 2], design.frames.gear.axes[:, 2])
    point, rho = central_axis_point(w, opts.closure, axes)
    fnorm = np.linalg.norm(w.force, axis=1, keepdims=True)
    loa = np.divide(w.force, fnorm, out=np.zeros_like(w.force), where=fnorm > 0)
    fp, fg = design.frames.pinion, design.frames.gear
    h_p = directional_vector(point, loa, fp.origin_array, fp.axes)
    h_g = directional_vector(point, loa, fg.origin_array, fg.axes)

    def grid(a: FloatArray) -> FloatArray:
        return a.reshape(n_roll, n_if, *a.shape[1:])

    h_p, h_g = grid(h_p), grid(h_g)
    te0_pairs = _pair_unloaded_te(lc, pairs)
    common = first_touch(lc.te_unloaded, opts.flank)
    if kind == "multi" and opts.unloaded_te == "per_pair":
        dtheta0 = te0_pairs
    else:
        dtheta0 = np.repeat(common[:, None], n_if, axis=1)
    lam_gz = h_g[..., 5]
    wrench = Wrench(grid(w.force), grid(w.moment), grid(w.force_sum), grid(w.first_moment))
    return _Interfaces(
        wrench,
        grid(point),
        grid(rho),
        grid(loa),
        h_p,
        h_g,
        lam_gz * lc.te_loaded[:, None],
        lam_gz * np.nan_to_num(dtheta0),
        pairs,
    )


def first_touch(te_unloaded: FloatArray, flank: str) -> FloatArray:
    """The mesh's unloaded TE per roll angle: the pair that touches first, shape (n_roll,).

    Drive-flank angles are positive (the gear lags), so the first touch is the smallest;
    coast-flank angles are negative (the gear leads), so it is the largest. NaN (no cells) is
    ignored.
    """
    if flank == "coast":
        return np.asarray(np.max(np.where(np.isnan(te_unloaded), -np.inf, te_unloaded), axis=1))
    return np.asarray(np.min(np.where(np.isnan(te_unloaded), np.inf, te_unloaded), axis=1))


def _pair_unloaded_te(lc: LtcaLoadCase, pairs: npt.NDArray[np.int64]) -> FloatArray:
    """te_unloaded of ``lc`` reindexed to ``pairs`` (shape (n_roll, len(pairs)), NaN if absent)."""
    out = np.full((lc.n_roll, pairs.shape[0]), np.nan)
    idx = np.searchsorted(lc.pairs, pairs)
    last = lc.pairs.shape[0] - 1
    present = (idx <= last) & (lc.pairs[np.minimum(idx, last)] == pairs)
    out[:, present] = lc.te_unloaded[:, idx[present]]
    return out


def _contact_mask(force: FloatArray, grazing: float) -> npt.NDArray[np.bool_]:
    total = force.sum(axis=1, keepdims=True)
    return np.asarray((force > 0) & (force >= grazing * total))


def _secant(
    itf: _Interfaces, in_contact: npt.NDArray[np.bool_], lc_index: int, torque: float
) -> FloatArray:
    force = np.linalg.norm(itf.wrench.force, axis=-1)
    compression = itf.te_loaded - itf.te_unloaded
    bad = in_contact & (compression <= 0)
    if np.any(bad):
        k, j = np.argwhere(bad)[0]
        raise SolverInputError(
            f"load_cases[{lc_index}] ({torque:g} N·m), roll {k}, pair {itf.pairs[j]}: loaded TE "
            f"does not exceed the pair's unloaded TE although it carries {force[k, j]:.4g} N; "
            "the TE data contradict the contact forces"
        )
    safe = np.where(in_contact, compression, 1.0)
    return np.where(in_contact, force / safe, 0.0)


def synthesize(
    ltca: LtcaData,
    design: Design,
    *,
    model: MeshModel = "multi",
    pinion_torque: float | None = None,
    options: SynthesisOptions | None = None,
) -> MeshTable:
    """Synthesize single-point or multi-point mesh parameters from LTCA data.

    Parameters
    ----------
    ltca : LtcaData
        Validated LTCA results (see :mod:`solver.ltca.format`).
    design : Design
        Supplies the body frames (for h_p, h_g) and the tooth counts.
    model : {"single", "multi"}
        One interface for the whole mesh, or one per tooth pair present in the cycle.
    pinion_torque : float, N·m, optional
        Which load case; required when the data hold several.
    options : SynthesisOptions, optional

    Returns
    -------
    MeshTable

    Raises
    ------
    SolverInputError
        On an unknown option, a missing load case, tooth counts that disagree with the design,
        or TE data that contradict the forces.
    """
    opts = options or SynthesisOptions()
    if model not in MESH_MODELS:
        raise SolverInputError(f"model must be one of {list(MESH_MODELS)}, not {model!r}")
    if (ltca.teeth_pinion, ltca.teeth_gear) != (design.teeth.pinion, design.teeth.gear):
        raise SolverInputError(
            f"LTCA tooth counts {ltca.teeth_pinion}/{ltca.teeth_gear} disagree with the design's "
            f"teeth {design.teeth.pinion}/{design.teeth.gear}"
        )
    lc, lc_index = _select_case(ltca, pinion_torque)
    pairs = np.unique(np.concatenate([c.cells.pair for c in ltca.load_cases]))
    if model == "single":
        pairs_if = np.zeros(1, dtype=np.int64)
    else:
        pairs_if = pairs.astype(np.int64)
    itf = _interfaces(lc, design, model, opts, pairs_if)
    force = np.linalg.norm(itf.wrench.force, axis=-1)
    in_contact = _contact_mask(force, opts.grazing)
    k_sec = _secant(itf, in_contact, lc_index, lc.pinion_torque)
    k_inc = _incremental(ltca, lc_index, design, model, opts, pairs_if, itf, in_contact)
    if opts.stiffness == "incremental" and k_inc is None:
        raise SolverInputError(
            "stiffness='incremental' needs a second load case at a higher torque on the same roll "
            f"grid; the LTCA data has {len(ltca.load_cases)}"
        )
    stiffness = k_inc if (opts.stiffness == "incremental" and k_inc is not None) else k_sec
    return MeshTable(
        kind=model,
        teeth_pinion=ltca.teeth_pinion,
        teeth_gear=ltca.teeth_gear,
        pinion_torque=lc.pinion_torque,
        pairs=pairs_if,
        roll_angles=lc.roll_angles,
        force_vector=itf.wrench.force,
        moment=itf.wrench.moment,
        force=force,
        line_of_action=itf.loa,
        mesh_point=itf.point,
        dropped_couple=itf.rho,
        h_pinion=itf.h_p,
        h_gear=itf.h_g,
        te_loaded=itf.te_loaded,
        te_unloaded=itf.te_unloaded,
        stiffness=stiffness,
        stiffness_secant=k_sec,
        stiffness_incremental=k_inc,
        in_contact=in_contact,
        te_angular_loaded=np.array(lc.te_loaded),
        options={"model": model, **{k: v for k, v in asdict(opts).items()}},
    )


def _incremental(
    ltca: LtcaData,
    lc_index: int,
    design: Design,
    model: str,
    opts: SynthesisOptions,
    pairs: npt.NDArray[np.int64],
    itf: _Interfaces,
    in_contact: npt.NDArray[np.bool_],
) -> FloatArray | None:
    """ΔF/Δe_L per interface between this load case and the next higher (else the next lower)."""
    cases = ltca.load_cases
    other_index = lc_index + 1 if lc_index + 1 < len(cases) else lc_index - 1
    if other_index < 0:
        return None
    lc, other = cases[lc_index], cases[other_index]
    if other.n_roll != lc.n_roll or not np.allclose(
        other.roll_angles, lc.roll_angles, rtol=0, atol=1e-12
    ):
        return None
    oitf = _interfaces(other, design, model, opts, pairs)
    d_force = np.linalg.norm(oitf.wrench.force, axis=-1) - np.linalg.norm(itf.wrench.force, axis=-1)
    d_te = oitf.te_loaded - itf.te_loaded
    ok = in_contact & (np.abs(d_te) > 0)
    return np.where(ok, d_force / np.where(ok, d_te, 1.0), 0.0)
