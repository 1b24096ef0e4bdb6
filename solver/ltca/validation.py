"""Semantic checks of in-memory LTCA data against ``docs/ltca-format.md``, and their tolerances.

:func:`validate` checks an :class:`~solver.ltca.data.LtcaData` (from an importer, the built-in
LTCA or a test) and returns every :class:`~solver.errors.Problem` found, located by attribute
path (``"load_cases[0].cells.normal[17]"``, which is also the JSON path). The checks are the
rules of the format: positive tooth counts, a named source tool, source texts within their
limits and free of control characters (:mod:`solver.fields`), per cell finite values, a unit
normal, f ≥ 0 and area ≥ 0, a valid flank code; per load case a uniform roll grid over exactly
one mesh cycle, existing roll indices and listed pairs, no cell given twice (same roll index,
pair, flank and position), contact cells at every roll angle and for every pair,
``te_unloaded`` finite exactly where a pair has cells, Σ f > 0 per roll angle;
across load cases distinct, non-zero torques in ascending order; and, with a design, the tooth
counts, the sense of the normals and the plausible range of the positions.

Each check reports an :class:`_Issue` (a message at a field path); :func:`validate` turns them
into problems, and the readers (:mod:`solver.ltca._reading`) run the same checks on what they
read and map each issue to its location in the file. Values are SI (m, N, Pa, rad, N·m); array
shapes are those of :mod:`solver.ltca.data`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.errors import LtcaFormatError, Problem
from solver.fields import NAME_MAX, NOTE_MAX, VERSION_MAX, text_problem
from solver.geometry import rotation_radius_z
from solver.ltca.data import COAST, DRIVE, ContactCells, LtcaData, LtcaLoadCase, LtcaSource

__all__ = [
    "FORCE_RTOL",
    "NORMAL_TOLERANCE",
    "POSITION_RANGE_FACTOR",
    "ROLL_GRID_RTOL",
    "TORQUE_RTOL",
    "validate",
]

FloatArray = npt.NDArray[np.float64]

#: Largest accepted | ‖n‖ − 1 | of a cell normal.
NORMAL_TOLERANCE = 1e-6
#: Largest accepted |φ_k − (φ_0 + k Δφ / n_roll)|, as a fraction of the mesh cycle Δφ = 2π/N_p.
ROLL_GRID_RTOL = 1e-6
#: Largest accepted |f − p a| / max(|f|, |p a|) when force, pressure and area are all given.
FORCE_RTOL = 1e-6
#: Two load cases are duplicates when |T_1 − T_2| ≤ TORQUE_RTOL · max(1, |T_2|) (as ``load_case``).
TORQUE_RTOL = 1e-9
#: Cells must lie within this factor × (gear mean pitch radius + |O_p − O_g|) of O_g.
POSITION_RANGE_FACTOR = 3.0


# --------------------------------------------------------------------------------------------
# Problems found in memory: a field path, later mapped to a file location
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Issue:
    """A problem at ``load_cases[load_case].field[index]...`` (or at top-level ``field``)."""

    message: str
    field: str
    load_case: int | None = None
    index: tuple[int, ...] = ()
    #: Another cell the message refers to as ``{other}`` (a duplicate's first occurrence).
    other: int | None = None

    @property
    def path(self) -> str:
        head = self.field
        if self.load_case is not None:
            head = f"load_cases[{self.load_case}]" + (f".{self.field}" if self.field else "")
        return (head + "".join(f"[{k}]" for k in self.index)) or "(root)"

    def worded(self, other: str) -> str:
        """The message with ``other`` (where the other cell is) in place of ``{other}``."""
        return self.message.replace("{other}", other)

    def problem(self) -> Problem:
        """The issue as a problem located by attribute path (also the JSON path)."""
        if self.other is None:
            return Problem(self.path, self.message)
        return Problem(self.path, self.worded(replace(self, index=(self.other,)).path))


def _flag(mask: npt.ArrayLike, field: str, describe: Callable[[int], str]) -> list[_Issue]:
    """One issue per true entry k of ``mask``, with message ``describe(k)``."""
    return [_Issue(describe(k), field, index=(k,)) for k in np.flatnonzero(mask).tolist()]


def _vec(v: npt.ArrayLike) -> str:
    return "(" + ", ".join(f"{x:.9g}" for x in np.asarray(v, dtype=np.float64).tolist()) + ")"


def _tagged(load_case: int, issues: Sequence[_Issue]) -> list[_Issue]:
    return [replace(x, load_case=load_case) for x in issues]


# --------------------------------------------------------------------------------------------
# Semantic validation
# --------------------------------------------------------------------------------------------


def validate(data: LtcaData, design: Design | None = None) -> list[Problem]:
    """Check in-memory LTCA data against the semantic rules of the format.

    Parameters
    ----------
    data : LtcaData
        The data to check (from an importer, the built-in LTCA or a test).
    design : Design, optional
        When given, also check the tooth counts against it, that cell positions are plausibly in
        metres, and that each tooth pair's normals point along the force on the gear.

    Returns
    -------
    list of Problem
        Every problem found; empty when the data is valid. Locations are attribute paths such as
        ``"load_cases[0].cells.normal[17]"`` or ``"load_cases[1].te_unloaded[3][0]"``.
    """
    issues = _header_issues(data.teeth_pinion, data.teeth_gear, data.source, design)
    if not data.load_cases:
        issues.append(_Issue("no load cases", "load_cases"))
    pitch = _pitch(data.teeth_pinion)
    for i, lc in enumerate(data.load_cases):
        issues += _tagged(i, _load_case_issues(lc, pitch, design))
    torques = [lc.pinion_torque for lc in data.load_cases]
    issues += _torque_issues(list(enumerate(torques))) + _order_issues(torques)
    return [x.problem() for x in issues]


def _pitch(teeth_pinion: int | None) -> float | None:
    """Δφ = 2π/N_p, rad; None where N_p is unknown or invalid."""
    return None if teeth_pinion is None or teeth_pinion < 1 else 2.0 * math.pi / teeth_pinion


def _header_issues(
    teeth_pinion: int | None, teeth_gear: int | None, source: LtcaSource, design: Design | None
) -> list[_Issue]:
    issues = []
    for name, value in (("teeth_pinion", teeth_pinion), ("teeth_gear", teeth_gear)):
        expected = None if design is None else getattr(design.teeth, name.removeprefix("teeth_"))
        if value is not None and value < 1:
            issues.append(_Issue(f"{name} must be a positive integer, got {value}", name))
        elif value is not None and expected is not None and value != expected:
            issues.append(_Issue(f"{name} is {value} but the design has {expected}", name))
    if not source.tool.strip():
        issues.append(
            _Issue("no source tool: name the program that produced the data", "source.tool")
        )
    limits = (("tool", NAME_MAX, False), ("version", VERSION_MAX, False), ("notes", NOTE_MAX, True))
    for name, limit, multiline in limits:
        problem = text_problem(getattr(source, name), limit, multiline)
        if problem is not None:
            issues.append(_Issue(f"source {name} {problem}", f"source.{name}"))
    return issues


def _load_case_issues(lc: LtcaLoadCase, pitch: float | None, design: Design | None) -> list[_Issue]:
    """Every issue of one load case (locations relative to the load case)."""
    issues = _cell_issues(lc.cells)
    if len(lc.cells) == 0:
        return [*issues, _Issue("the load case has no contact cells", "cells")]
    issues += _finite_issues(lc.te_loaded, "te_loaded", "te_loaded")
    if pitch is not None:
        issues += _grid_issues(lc.roll_angles, pitch)
    index_issues = _index_issues(lc)
    if index_issues:
        return issues + index_issues
    issues += (_duplicate_issues(lc.cells) + _coverage_issues(lc) + _te_unloaded_issues(lc)
               + _roll_load_issues(lc))
    if design is not None:
        issues += _direction_issues(lc.cells, design) + _position_issues(lc.cells, design)
    return issues


def _cell_issues(cells: ContactCells) -> list[_Issue]:
    """Checks of each cell on its own: finite values, unit normal, f ≥ 0, area ≥ 0, flank code."""
    pos, nrm, flank = cells.position, cells.normal, cells.flank
    length = np.linalg.norm(nrm, axis=1)
    issues = _flag(
        ~np.isfinite(pos).all(axis=1),
        "cells.position",
        lambda k: f"position {_vec(pos[k])} m is not finite",
    )
    issues += _flag(
        ~np.isfinite(nrm).all(axis=1),
        "cells.normal",
        lambda k: f"normal {_vec(nrm[k])} is not finite",
    )
    issues += _flag(
        np.abs(length - 1.0) > NORMAL_TOLERANCE,
        "cells.normal",
        lambda k: (
            f"normal {_vec(nrm[k])} has length {length[k]:.9g}; it must be a unit vector "
            f"(| |n| - 1 | <= {NORMAL_TOLERANCE:g})"
        ),
    )
    issues += _nonnegative_issues(cells.force, "cells.force", "force", "N")
    if cells.area is not None:
        issues += _nonnegative_issues(cells.area, "cells.area", "area", "m^2")
    return issues + _flag(
        ~np.isin(flank, (DRIVE, COAST)),
        "cells.flank",
        lambda k: f"flank code {flank[k]} is neither DRIVE ({DRIVE}) nor COAST ({COAST})",
    )


def _finite_issues(values: FloatArray, field: str, name: str) -> list[_Issue]:
    return _flag(~np.isfinite(values), field, lambda k: f"{name} {values[k]!r} is not finite")


def _nonnegative_issues(values: FloatArray, field: str, name: str, unit: str) -> list[_Issue]:
    return _finite_issues(values, field, name) + _flag(
        values < 0.0, field, lambda k: f"{name} {values[k]:.9g} {unit} is negative; it must be >= 0"
    )


def _grid_issues(angles: FloatArray, pitch: float) -> list[_Issue]:
    """φ_k = φ_0 + k Δφ/n within ROLL_GRID_RTOL · Δφ: uniform, one mesh cycle, no endpoint."""
    n = angles.size
    if n == 0:
        return [_Issue("no roll angles: a load case needs at least one", "roll_angles")]
    if not np.isfinite(angles).all():
        return _finite_issues(angles, "roll_angles", "roll angle")
    expected = angles[0] + np.arange(n) * (pitch / n)
    off = np.flatnonzero(np.abs(angles - expected) > ROLL_GRID_RTOL * pitch)
    if off.size == 0:
        return []
    k = int(off[0])
    message = (
        f"roll angles must be uniform over exactly one mesh cycle 2π/N_p = {pitch:.9g} rad, "
        f"endpoint excluded (φ_k = φ_0 + k·Δφ/{n}, tolerance {ROLL_GRID_RTOL:g}·Δφ): roll_index "
        f"{k} is {angles[k]:.9g} rad, expected {expected[k]:.9g} rad"
    )
    return [_Issue(message + _grid_hint(angles, pitch), "roll_angles", index=(k,))]


def _grid_hint(angles: FloatArray, pitch: float) -> str:
    """A likely cause of a bad roll grid that is itself uniform ("" if none)."""
    n = angles.size
    step = float(angles[-1] - angles[0]) / max(n - 1, 1)
    if n < 2 or step <= 0.0 or np.max(np.abs(np.diff(angles) - step)) > ROLL_GRID_RTOL * pitch:
        return ""
    per_cycle = pitch / step
    m = round(per_cycle)
    if m == 0 or abs(per_cycle - m) > ROLL_GRID_RTOL * per_cycle:
        return (
            f"; the step {step:.6g} rad does not divide the mesh cycle (wrong teeth_pinion, "
            "or angles not in the declared unit?)"
        )
    if m == n - 1:
        return "; the grid includes the endpoint φ_0 + Δφ, which must be left out"
    if m > n:
        return (
            f"; the step implies {m} roll angles per mesh cycle but {n} are given "
            "(missing roll angles?)"
        )
    return f"; the step implies {m} roll angles per mesh cycle, so the grid spans {n / m:g} cycles"


def _index_issues(lc: LtcaLoadCase) -> list[_Issue]:
    """Pairs strictly ascending; cells refer to existing roll angles and to listed pairs."""
    pairs, ri, pair = lc.pairs, lc.cells.roll_index, lc.cells.pair
    issues = _flag(
        np.concatenate([[False], np.diff(pairs) <= 0]),
        "pairs",
        lambda j: f"pairs must be strictly ascending: {pairs[j]} follows {pairs[j - 1]}",
    )
    issues += _flag(
        (ri < 0) | (ri >= lc.n_roll),
        "cells.roll_index",
        lambda k: f"roll_index {ri[k]} is outside 0..{lc.n_roll - 1}",
    )
    return issues + _flag(
        ~np.isin(pair, pairs),
        "cells.pair",
        lambda k: f"pair {pair[k]} is not listed in pairs {pairs.tolist()}",
    )


def _duplicate_issues(cells: ContactCells) -> list[_Issue]:
    """No two cells share roll index, pair, flank and position: a repeated cell would add its
    force twice. Reported at each repetition, naming the first occurrence."""
    if len(cells) < 2:
        return []
    keys = np.column_stack(
        [cells.roll_index, cells.pair, cells.flank, cells.position]
    ).astype(np.float64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    origin = first[inverse.reshape(-1)]
    return [
        _Issue(
            "duplicate cell: the same roll_index, pair, flank and position as the cell at "
            "{other}; give each contact cell once",
            "cells.position",
            index=(k,),
            other=int(origin[k]),
        )
        for k in np.flatnonzero(origin != np.arange(len(cells))).tolist()
    ]


def _coverage_issues(lc: LtcaLoadCase) -> list[_Issue]:
    """Every roll angle and every listed pair has contact cells."""
    count = np.bincount(lc.cells.roll_index, minlength=lc.n_roll)
    issues = _flag(
        count == 0,
        "roll_angles",
        lambda k: f"missing roll angles: roll_index {k} has no contact cells",
    )
    return issues + _flag(
        ~np.isin(lc.pairs, lc.cells.pair),
        "pairs",
        lambda j: f"pair {lc.pairs[j]} has no contact cells; list only pairs in contact",
    )


def _te_unloaded_issues(lc: LtcaLoadCase) -> list[_Issue]:
    """te_unloaded is finite where the pair has cells at that roll angle and NaN elsewhere."""
    te = lc.te_unloaded
    has = np.zeros(te.shape, dtype=np.bool_)
    has[lc.cells.roll_index, np.searchsorted(lc.pairs, lc.cells.pair)] = True
    issues = []
    for k, j in np.argwhere((has & ~np.isfinite(te)) | (~has & ~np.isnan(te))).tolist():
        p, v = lc.pairs[j], te[k, j]
        message = (
            f"te_unloaded of pair {p} at roll_index {k} is {v!r}; it must be finite because the "
            "pair has contact cells there"
            if has[k, j]
            else f"pair {p} has no contact cells at roll_index {k}, so its te_unloaded must be NaN "
            f"(null in JSON, no row in CSV), got {v!r}"
        )
        issues.append(_Issue(message, "te_unloaded", index=(k, j)))
    return issues


def _roll_load_issues(lc: LtcaLoadCase) -> list[_Issue]:
    total = np.bincount(lc.cells.roll_index, weights=lc.cells.force, minlength=lc.n_roll)
    count = np.bincount(lc.cells.roll_index, minlength=lc.n_roll)
    return _flag(
        (total <= 0.0) & (count > 0),
        "roll_angles",
        lambda k: f"all contact forces at roll_index {k} are zero; a loaded mesh needs Σ f > 0",
    )


def _direction_issues(cells: ContactCells, design: Design) -> list[_Issue]:
    """Per (roll, pair, flank): Σ f n·(Z_g × (r − O_g)) > 0 on the drive flank, < 0 on coast."""
    gear = design.frames.gear
    lever = rotation_radius_z(cells.position, cells.normal, gear.origin_array, gear.z)
    moment = cells.force * lever
    keys = np.stack([cells.roll_index, cells.pair, cells.flank], axis=1)
    groups, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    total = np.bincount(inverse, weights=moment, minlength=len(groups))
    load = np.bincount(inverse, weights=cells.force, minlength=len(groups))
    drive = groups[:, 2] == DRIVE
    bad = (load > 0.0) & ~(np.where(drive, total, -total) > 0.0)
    issues = []
    for g in np.flatnonzero(bad).tolist():
        k, p, _ = groups[g].tolist()
        flank, sign = ("drive", ">") if drive[g] else ("coast", "<")
        message = (
            f"{flank}-flank cells of pair {p} at roll_index {k}: Σ f n·(Z_g × (r − O_g)) = "
            f"{total[g]:.6g} N·m, must be {sign} 0; normals must point along the force on the "
            "gear (flipped normals?)"
        )
        issues.append(_Issue(message, "cells.normal", index=(int(first[g]),)))
    return issues


def _position_issues(cells: ContactCells, design: Design) -> list[_Issue]:
    """Cells within POSITION_RANGE_FACTOR · (r_gm + |O_p − O_g|) of O_g (catches mm as m)."""
    o_g = design.frames.gear.origin_array
    offset = float(np.linalg.norm(design.frames.pinion.origin_array - o_g))
    limit = POSITION_RANGE_FACTOR * (design.geometry.gear_mean_pitch_radius + offset)
    dist = np.linalg.norm(cells.position - o_g, axis=1)
    far = np.flatnonzero(dist > limit)
    if far.size == 0:
        return []
    message = (
        f"{far.size} of {len(cells)} cell positions lie farther than {limit:.4g} m from the gear "
        f"origin O_g (farthest {float(dist[far].max()):.4g} m); positions must be in the declared "
        "length unit (mm written as m?)"
    )
    return [_Issue(message, "cells.position", index=(int(far[0]),))]


def _torque_issues(cases: Sequence[tuple[int, float]]) -> list[_Issue]:
    """Torques finite, non-zero and distinct (within TORQUE_RTOL)."""
    issues: list[_Issue] = []
    seen: list[tuple[int, float]] = []
    for i, t in cases:
        if not math.isfinite(t) or t == 0.0:
            issues.append(
                _Issue(
                    f"pinion torque must be finite and non-zero (> 0 drive, < 0 coast), got {t!r}",
                    "pinion_torque",
                    i,
                )
            )
            continue
        dup = [j for j, s in seen if abs(s - t) <= TORQUE_RTOL * max(1.0, abs(t))]
        if dup:
            issues.append(
                _Issue(
                    f"duplicate load case: pinion torque {t:.9g} N·m is also that of "
                    f"load case {dup[0]}",
                    "pinion_torque",
                    i,
                )
            )
        seen.append((i, t))
    return issues


def _order_issues(torques: Sequence[float]) -> list[_Issue]:
    return [
        _Issue(
            f"load cases must be sorted by ascending pinion torque: {t:.9g} N·m follows "
            f"{s:.9g} N·m",
            "pinion_torque",
            i,
        )
        for i, (s, t) in enumerate(itertools.pairwise(torques), start=1)
        if t < s
    ]


def _raise_invalid(data: LtcaData) -> None:
    problems = validate(data)
    if problems:
        raise LtcaFormatError(problems)
