"""Mesh synthesis: LTCA contact cells → single-point and multi-point mesh parameters.

Implements physics.md §2.1–2.3 (seed paper eqs. 1–5): for each roll angle and each interface
(the whole mesh, or one tooth pair) the force F = Σ f_i n_i, line of action L = F/|F|, moment
M = Σ r_i × f_i n_i, a mesh point R on the central axis of that wrench, the directional vectors
h_p, h_g, the translational TEs e = λ_gz Δθ_g, and the mesh stiffness.

Modelling choices that change numbers are explicit options of :class:`SynthesisOptions`
(physics.md §8): per-pair or common unloaded TE, secant or incremental stiffness, the mesh-point
closure (which does not change the dynamics), and the grazing-contact threshold.

References
----------
Wang Y., Lim T.C., Yang J., "Multi-Point Mesh Modeling and Nonlinear Multi-Body Dynamics of
Hypoid Geared System", SAE Int. J. Passeng. Cars – Mech. Syst. 6(2), 2013, SAE 2013-01-1895.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.errors import SolverInputError
from solver.geometry import directional_vector
from solver.ltca.data import COAST, DRIVE, LtcaData, LtcaLoadCase
from solver.mesh_params import MeshKind, MeshTable

FloatArray = npt.NDArray[np.float64]

MESH_KINDS: tuple[str, ...] = ("single", "multi")
UNLOADED_TE_CHOICES: tuple[str, ...] = ("per_pair", "common")
STIFFNESS_CHOICES: tuple[str, ...] = ("secant", "incremental")
CLOSURES: tuple[str, ...] = ("centroid", "origin")
FLANK_CHOICES: tuple[str, ...] = ("drive", "coast")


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
    closure : {"centroid", "origin"}
        Mesh point on the central axis nearest the force-weighted cell centroid (default,
        independent of the frame origin) or nearest the global origin (R_0 = F × M / |F|²).
        Both give the same directional vectors, so the dynamics do not depend on it.
    grazing : float
        Interfaces carrying less than ``grazing`` × the total mesh force at a roll angle are
        treated as out of contact (k = 0), since (e_L − e_0) → 0 makes k ill-conditioned.
    flank : {"drive", "coast"}
        Which flank's cells to synthesize.
    """

    unloaded_te: Literal["per_pair", "common"] = "per_pair"
    stiffness: Literal["secant", "incremental"] = "secant"
    closure: Literal["centroid", "origin"] = "centroid"
    grazing: float = 1e-3
    flank: Literal["drive", "coast"] = "drive"

    def __post_init__(self) -> None:
        for name, legal in (
            ("unloaded_te", UNLOADED_TE_CHOICES),
            ("stiffness", STIFFNESS_CHOICES),
            ("closure", CLOSURES),
            ("flank", FLANK_CHOICES),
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


def central_axis_point(w: Wrench, closure: str = "centroid") -> tuple[FloatArray, FloatArray]:
    """Mesh point on the central axis of each wrench, and the dropped-couple fraction.

    ``centroid``: c = Σ f r / Σ f, M_c = M − c × F, R = c + F × M_c / |F|² (the central-axis
    point nearest c). ``origin``: R = F × M / |F|². Both satisfy R × F = M − (M·L) L.

    Returns
    -------
    point : ndarray, shape (n, 3), m (zero where |F| = 0)
    rho : ndarray, shape (n,)
        |M·L| / |M|, the fraction of the moment dropped by a single force (0 where M = 0).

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
    if closure == "centroid":
        c = w.first_moment / np.where(w.force_sum > 0, w.force_sum, 1.0)[:, None]
        m_c = w.moment - np.cross(c, w.force)
        point = c + np.cross(w.force, m_c) / safe_f2[:, None]
    else:
        point = np.cross(w.force, w.moment) / safe_f2[:, None]
    point[~ok] = 0.0
    m_norm = np.linalg.norm(w.moment, axis=1)
    along = np.abs(np.einsum("ij,ij->i", w.moment, w.force)) / np.sqrt(safe_f2)
    rho = np.divide(along, m_norm, out=np.zeros_like(m_norm), where=(m_norm > 0) & ok)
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
    point, rho = central_axis_point(w, opts.closure)
    fnorm = np.linalg.norm(w.force, axis=1, keepdims=True)
    loa = np.divide(w.force, fnorm, out=np.zeros_like(w.force), where=fnorm > 0)
    fp, fg = design.frames.pinion, design.frames.gear
    h_p = directional_vector(point, loa, fp.origin_array, fp.axes)
    h_g = directional_vector(point, loa, fg.origin_array, fg.axes)

    def grid(a: FloatArray) -> FloatArray:
        return a.reshape(n_roll, n_if, *a.shape[1:])

    h_p, h_g = grid(h_p), grid(h_g)
    te0_pairs = _pair_unloaded_te(lc, pairs)
    common = np.nanmin(np.where(np.isnan(lc.te_unloaded), np.inf, lc.te_unloaded), axis=1)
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
    model: MeshKind = "multi",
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
    if model not in MESH_KINDS:
        raise SolverInputError(f"model must be one of {list(MESH_KINDS)}, not {model!r}")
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
