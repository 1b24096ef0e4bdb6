"""The neutral LTCA file format ``hypodyn-ltca`` version 1, as CSV and as JSON.

The specification, written for LTCA vendors, is ``docs/ltca-format.md``; this module implements it.
Functions take and return the *text* of a file (the solver does no file access):

* :func:`dumps_csv` / :func:`dumps_json` write :class:`~solver.ltca.data.LtcaData` with
  ``repr``-exact floats, so ``loads_csv(dumps_csv(d))`` and ``loads_json(dumps_json(d))``
  reproduce every array bit for bit;
* :func:`loads_csv` / :func:`loads_json` / :func:`loads` (which sniffs the format) read and
  validate strictly, convert declared non-SI units to SI, and raise
  :class:`~solver.errors.LtcaFormatError` listing every problem with its location in the file:
  ``"row 14, column nx"`` for CSV, ``"load_cases[0].cells.normal[17]"`` for JSON;
* :func:`validate` runs the semantic checks on in-memory data (locations are attribute paths of
  :class:`~solver.ltca.data.LtcaData`, which coincide with the JSON paths).

A check that compares values across cells of a load case (roll grid, unloaded TE coverage, normal
orientation, ...) runs once the metadata and every row of that load case have parsed; the
per-value checks always run, so a file with several kinds of mistakes reports them all.

Examples
--------
>>> try:
...     loads_csv("# format: hypodyn-ltca 2\\n")
... except LtcaFormatError as err:
...     print(err.problems[0])
row 1, column format: unsupported format version 2; this reader supports hypodyn-ltca 1
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.errors import LtcaFormatError, Problem
from solver.geometry import rotation_radius_z
from solver.ltca.data import (
    COAST,
    DRIVE,
    FLANKS,
    FORMAT_NAME,
    FORMAT_VERSION,
    ContactCells,
    LtcaData,
    LtcaLoadCase,
    LtcaSource,
)

__all__ = [
    "FORCE_RTOL",
    "NORMAL_TOLERANCE",
    "POSITION_RANGE_FACTOR",
    "ROLL_GRID_RTOL",
    "SI_UNITS",
    "TORQUE_RTOL",
    "UNITS",
    "dumps_csv",
    "dumps_json",
    "loads",
    "loads_csv",
    "loads_json",
    "validate",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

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

#: Accepted units per quantity and their factor to SI; the first one of each is the SI unit.
UNITS: Mapping[str, Mapping[str, float]] = {
    "length": {"m": 1.0, "mm": 1e-3},
    "area": {"m^2": 1.0, "mm^2": 1e-6},
    "force": {"N": 1.0},
    "pressure": {"Pa": 1.0, "MPa": 1e6},
    "torque": {"N*m": 1.0},
    "roll_angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "te": {"rad": 1.0, "urad": 1e-6},
}
#: The SI unit of each quantity; the writers always declare these.
SI_UNITS: Mapping[str, str] = {q: next(iter(u)) for q, u in UNITS.items()}

_CSV_WRITE_COLUMNS = (
    "load_case",
    "pinion_torque",
    "roll_index",
    "roll_angle",
    "te_loaded",
    "pair",
    "te_unloaded",
    "flank",
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "force",
    "area",
)
_CSV_OPTIONAL = ("force", "pressure", "area")
_CSV_REQUIRED = tuple(c for c in _CSV_WRITE_COLUMNS if c not in _CSV_OPTIONAL)
_CSV_COLUMNS = (*_CSV_REQUIRED, *_CSV_OPTIONAL)
#: Float columns and the quantity whose unit applies (None: dimensionless).
_CSV_FLOATS: Mapping[str, str | None] = {
    "pinion_torque": "torque",
    "roll_angle": "roll_angle",
    "te_loaded": "te",
    "te_unloaded": "te",
    "x": "length",
    "y": "length",
    "z": "length",
    "nx": None,
    "ny": None,
    "nz": None,
    "force": "force",
    "pressure": "pressure",
    "area": "area",
}
#: Integer columns and whether they must be non-negative.
_CSV_INTS: Mapping[str, bool] = {"load_case": True, "roll_index": True, "pair": False}
#: Cell columns: a cell is usable only where all of them parsed.
_CSV_CELL_COLUMNS = ("roll_index", "pair", "flank", "x", "y", "z", "nx", "ny", "nz", *_CSV_OPTIONAL)
#: CSV column of each field of a load case, for locating a problem found in memory.
_CSV_COLUMN_OF = {
    "pinion_torque": "pinion_torque",
    "roll_angles": "roll_angle",
    "te_loaded": "te_loaded",
    "te_unloaded": "te_unloaded",
    "pairs": "pair",
    "cells": "load_case",
    "cells.roll_index": "roll_index",
    "cells.pair": "pair",
    "cells.flank": "flank",
    "cells.position": "x",
    "cells.normal": "nx",
    "cells.force": "force",
    "cells.pressure": "pressure",
    "cells.area": "area",
}
_CSV_META_KEYS = (
    "format",
    "teeth_pinion",
    "teeth_gear",
    "units",
    "source_tool",
    "source_version",
    "source_notes",
)
_JSON_TOP_KEYS = (
    "format",
    "version",
    "teeth_pinion",
    "teeth_gear",
    "units",
    "source",
    "load_cases",
)
_JSON_CASE_KEYS = ("pinion_torque", "roll_angles", "te_loaded", "pairs", "te_unloaded", "cells")
_JSON_CELL_KEYS = ("roll_index", "pair", "flank", "position", "normal")
_FLOAT = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_FLOAT_RE = re.compile(_FLOAT)
_FLOAT_COLUMN_RE = re.compile(rf"(?:{_FLOAT}\n)*{_FLOAT}")
_INT_RE = re.compile(r"[+-]?\d+")
_INT_COLUMN_RE = re.compile(r"(?:[+-]?\d+\n)*[+-]?\d+")
_INT_LIMIT = 2**53  # integers travel as exact float64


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

    @property
    def path(self) -> str:
        head = self.field
        if self.load_case is not None:
            head = f"load_cases[{self.load_case}]" + (f".{self.field}" if self.field else "")
        return (head + "".join(f"[{k}]" for k in self.index)) or "(root)"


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
    return [Problem(x.path, x.message) for x in issues]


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
    issues += _coverage_issues(lc) + _te_unloaded_issues(lc) + _roll_load_issues(lc)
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


# --------------------------------------------------------------------------------------------
# What a reader produced, checked the same way for both formats
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Header:
    teeth_pinion: int | None
    teeth_gear: int | None
    factors: Mapping[str, float]  # to SI, per quantity of UNITS
    source: LtcaSource
    ok: bool  # all metadata read without a problem


@dataclass(frozen=True)
class _RawCells:
    """The cells of one load case as read; NaN where force, pressure or area is not given."""

    roll_index: IntArray
    pair: IntArray
    flank: IntArray
    position: FloatArray
    normal: FloatArray
    force: FloatArray
    pressure: FloatArray
    area: FloatArray
    parsed: BoolArray  # every value of the cell parsed


@dataclass(frozen=True)
class _RawCase:
    """One load case as read; the arrays are None where they could not be read."""

    torque: float | None = None
    roll_angles: FloatArray | None = None
    te_loaded: FloatArray | None = None
    pairs: IntArray | None = None
    te_unloaded: FloatArray | None = None
    cells: _RawCells | None = None
    clean: bool = False  # read without a problem


def _format_problem(name: object, version: object) -> str | None:
    if name != FORMAT_NAME:
        return f"format is {name!r}, expected {FORMAT_NAME!r}"
    if isinstance(version, bool) or version != FORMAT_VERSION:
        return (
            f"unsupported format version {version!r}; this reader supports "
            f"{FORMAT_NAME} {FORMAT_VERSION}"
        )
    return None


def _unit_factors(units: Mapping[str, str]) -> tuple[dict[str, float], list[tuple[str, str]]]:
    """The SI factor of each quantity (1 where invalid) and the (quantity, message) problems."""
    factors = dict.fromkeys(UNITS, 1.0)
    problems = [
        (q, f"unknown quantity {q!r}; the quantities are {', '.join(UNITS)}")
        for q in units
        if q not in UNITS
    ]
    for q, accepted in UNITS.items():
        unit = units.get(q)
        if unit is None:
            problems.append((q, f"no unit declared for {q} (SI: {q}={SI_UNITS[q]})"))
        elif unit not in accepted:
            problems.append((q, f"unsupported {q} unit {unit!r}; accepted: {', '.join(accepted)}"))
        else:
            factors[q] = accepted[unit]
    return factors, problems


def _assemble_cells(raw: _RawCells) -> tuple[ContactCells, BoolArray, list[_Issue]]:
    """Force from force, or from pressure × area; the usable cells; the issues found."""
    f, p, a = raw.force, raw.pressure, raw.area
    has_f, has_p, has_a = ~np.isnan(f), ~np.isnan(p), ~np.isnan(a)
    ok, pa = raw.parsed, p * a
    clash = np.abs(f - pa) > FORCE_RTOL * np.maximum(np.abs(f), np.abs(pa))
    checks: list[tuple[BoolArray, str, Callable[[int], str]]] = [
        (
            has_p & (p < 0.0),
            "cells.pressure",
            lambda k: f"pressure {p[k]:.9g} Pa is negative; it must be >= 0",
        ),
        (
            has_p & ~has_a,
            "cells.pressure",
            lambda k: "pressure given without area; give area too (force = pressure × area)",
        ),
        (~has_f & ~has_p, "cells.force", lambda k: "no force: give force, or pressure and area"),
        (
            has_f & has_p & has_a & clash,
            "cells.force",
            lambda k: (
                f"force {f[k]:.9g} N disagrees with pressure × area = {pa[k]:.9g} N (relative "
                f"tolerance {FORCE_RTOL:g})"
            ),
        ),
    ]
    issues = [x for mask, field, describe in checks for x in _flag(ok & mask, field, describe)]
    for mask, _, _ in checks:
        ok = ok & ~mask
    area: FloatArray | None = a if has_a.any() else None
    if has_a[ok].any() and not has_a[ok].all():
        area = None
        issues.append(
            _Issue(
                f"area given for {int(has_a[ok].sum())} of {int(ok.sum())} cells; give it for "
                "every cell of the load case or for none",
                "cells.area",
                index=(int(np.flatnonzero(ok & ~has_a)[0]),),
            )
        )
    cells = ContactCells(
        raw.roll_index, raw.pair, raw.flank, raw.position, raw.normal, np.where(has_f, f, pa), area
    )
    return cells, ok, issues


def _check_case(
    raw: _RawCase, pitch: float | None, design: Design | None, trusted: bool
) -> tuple[LtcaLoadCase | None, list[_Issue]]:
    """Build and check one load case; only the per-cell checks where it did not read cleanly."""
    if raw.cells is None:
        return None, []
    cells, ok, issues = _assemble_cells(raw.cells)
    if (
        trusted
        and raw.clean
        and not issues
        and raw.torque is not None
        and raw.roll_angles is not None
        and raw.te_loaded is not None
        and raw.pairs is not None
        and raw.te_unloaded is not None
    ):
        lc = LtcaLoadCase(
            raw.torque, raw.roll_angles, raw.te_loaded, raw.pairs, raw.te_unloaded, cells
        )
        return lc, _load_case_issues(lc, pitch, design)
    where = np.flatnonzero(ok)
    return None, issues + [
        replace(x, index=(int(where[x.index[0]]),)) for x in _cell_issues(cells.select(ok))
    ]


def _check_raw(
    cases: Sequence[_RawCase], header: _Header, design: Design | None
) -> tuple[list[LtcaLoadCase], list[_Issue]]:
    """Check everything read; return the load cases that read cleanly and every issue."""
    issues = _header_issues(header.teeth_pinion, header.teeth_gear, header.source, design)
    pitch = _pitch(header.teeth_pinion)
    built: list[tuple[int, LtcaLoadCase]] = []
    for i, raw in enumerate(cases):
        lc, found = _check_case(raw, pitch, design, header.ok)
        issues += _tagged(i, found)
        if lc is not None:
            built.append((i, lc))
    issues += _torque_issues([(i, lc.pinion_torque) for i, lc in built])
    return [lc for _, lc in built], issues


def _make_data(header: _Header, cases: Sequence[LtcaLoadCase]) -> LtcaData:
    assert header.teeth_pinion is not None and header.teeth_gear is not None
    ordered = tuple(sorted(cases, key=lambda lc: lc.pinion_torque))
    return LtcaData(header.teeth_pinion, header.teeth_gear, ordered, header.source)


def _raise_invalid(data: LtcaData) -> None:
    problems = validate(data)
    if problems:
        raise LtcaFormatError(problems)


def loads(text: str, design: Design | None = None) -> LtcaData:
    """Read LTCA data from CSV or JSON text: JSON if the first non-blank character is ``{``.

    Parameters
    ----------
    text : str
        The whole file.
    design : Design, optional
        Enables the checks against the design (see :func:`validate`).

    Returns
    -------
    LtcaData
        Load cases sorted by ascending pinion torque, in SI units.

    Raises
    ------
    LtcaFormatError
        Listing every problem found, each with its location in the file.
    """
    head = text.removeprefix("\ufeff").lstrip()
    return loads_json(text, design) if head.startswith("{") else loads_csv(text, design)


# --------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------

_Meta = Mapping[str, list[tuple[int, str]]]  # metadata key -> [(row, value)]


@dataclass(frozen=True)
class _At:
    """A CSV problem at a physical line (1-based) and a column name or metadata key."""

    row: int
    column: str
    message: str


@dataclass(frozen=True)
class _Table:
    """The data rows, column by column; ``ok[c]`` is false where column c did not parse."""

    rows: IntArray
    values: Mapping[str, FloatArray]  # every column as float (integers and flank codes exact)
    ok: Mapping[str, BoolArray]


@dataclass(frozen=True)
class _CsvIndex:
    """Where the cells of one load case are in the file, to locate the issues found in memory."""

    rows: IntArray
    roll_index: IntArray
    pair: IntArray
    pairs: IntArray


def dumps_csv(data: LtcaData) -> str:
    """Write LTCA data as ``hypodyn-ltca`` CSV: metadata lines, a header row, one row per cell.

    Parameters
    ----------
    data : LtcaData
        Valid data (see :func:`validate`). Floats are written with ``repr`` (exact round trip);
        area is written where present, pressure never.

    Returns
    -------
    str
        The CSV text, with ``\\n`` line ends.

    Raises
    ------
    LtcaFormatError
        If ``data`` is invalid, or if its source text cannot be written as metadata lines.
    """
    _raise_invalid(data)
    src = data.source
    bad = [
        Problem(
            f"source.{name}",
            f"{text!r} cannot be written as a CSV metadata line: it must "
            "be one line without leading or trailing whitespace",
        )
        for name, text in (("tool", src.tool), ("version", src.version))
        if "\n" in text or text != text.strip()
    ]
    if any(line != line.strip() for line in src.notes.split("\n")):
        bad.append(
            Problem(
                "source.notes",
                "to be written as CSV metadata lines, no line of the "
                "notes may have leading or trailing whitespace",
            )
        )
    if bad:
        raise LtcaFormatError(bad)
    meta = [
        ("format", f"{FORMAT_NAME} {FORMAT_VERSION}"),
        ("teeth_pinion", str(data.teeth_pinion)),
        ("teeth_gear", str(data.teeth_gear)),
        ("units", ", ".join(f"{q}={u}" for q, u in SI_UNITS.items())),
        ("source_tool", src.tool),
        ("source_version", src.version),
    ]
    meta += [("source_notes", line) for line in src.notes.split("\n") if src.notes]
    out = io.StringIO()
    out.writelines(f"# {key}: {value}".rstrip() + "\n" for key, value in meta)
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(_CSV_WRITE_COLUMNS)
    for i, lc in enumerate(data.load_cases):
        writer.writerows(_csv_rows(i, lc))
    return out.getvalue()


def _csv_rows(i: int, lc: LtcaLoadCase) -> Iterator[list[str]]:
    c, ri = lc.cells, lc.cells.roll_index
    te0 = lc.te_unloaded[ri, np.searchsorted(lc.pairs, c.pair)]
    area: list[float | None] = [None] * len(c) if c.area is None else c.area.tolist()
    for k, roll, tel, pair, t0, flank, pos, nrm, f, a in zip(
        ri.tolist(),
        lc.roll_angles[ri].tolist(),
        lc.te_loaded[ri].tolist(),
        c.pair.tolist(),
        te0.tolist(),
        c.flank.tolist(),
        c.position.tolist(),
        c.normal.tolist(),
        c.force.tolist(),
        area,
        strict=True,
    ):
        yield [
            str(i),
            repr(lc.pinion_torque),
            str(k),
            repr(roll),
            repr(tel),
            str(pair),
            repr(t0),
            FLANKS[flank],
            *map(repr, pos),
            *map(repr, nrm),
            repr(f),
            "" if a is None else repr(a),
        ]


def loads_csv(text: str, design: Design | None = None) -> LtcaData:
    """Read and validate ``hypodyn-ltca`` CSV text.

    Parameters
    ----------
    text : str
        The whole file (a leading BOM and ``\\r\\n`` line ends are accepted).
    design : Design, optional
        Enables the checks against the design (see :func:`validate`).

    Returns
    -------
    LtcaData
        Load cases sorted by ascending pinion torque, in SI units.

    Raises
    ------
    LtcaFormatError
        Listing every problem in file order, each located as ``"row R, column C"`` (R: 1-based
        line of the file; C: the column name, or the metadata key on a metadata line).
    """
    lines = [line.removesuffix("\r") for line in text.removeprefix("\ufeff").split("\n")]
    if not any(line.strip() for line in lines):
        raise LtcaFormatError([Problem("row 1, column format", "empty file")])
    found: list[_At] = []
    meta, header_at = _csv_metadata(lines, found)
    header, format_ok = _csv_header(meta, found)
    columns = None
    if header_at is None:
        found.append(
            _At(
                len(lines),
                "load_case",
                "no header row: expected a line naming the "
                f"columns, e.g. {','.join(_CSV_WRITE_COLUMNS)}",
            )
        )
    else:
        columns = _csv_columns(lines[header_at], header_at + 1, found)
    if not format_ok or header_at is None or columns is None:
        raise LtcaFormatError(_csv_problems(found))
    table = _csv_table(lines, header_at, columns, header.factors, found)
    cases, index = _csv_cases(table, header_at + 1, found)
    built, issues = _check_raw(cases, header, design)
    meta_rows = {key: entries[0][0] for key, entries in meta.items()}
    found += [_csv_locate(x, index, meta_rows) for x in issues]
    if found:
        raise LtcaFormatError(_csv_problems(found))
    return _make_data(header, built)


def _csv_problems(found: Sequence[_At]) -> list[Problem]:
    return [
        Problem(f"row {at.row}, column {at.column}", at.message)
        for at in sorted(found, key=lambda at: at.row)
    ]


def _csv_metadata(lines: Sequence[str], found: list[_At]) -> tuple[_Meta, int | None]:
    """The ``# key: value`` lines before the header row, and the header row's index."""
    meta: dict[str, list[tuple[int, str]]] = {}
    for at, line in enumerate(lines):
        if not line.strip():
            continue
        if not line.startswith("#"):
            return meta, at
        key, sep, value = line[1:].partition(":")
        key = key.strip()
        if not sep or key not in _CSV_META_KEYS:
            found.append(
                _At(
                    at + 1,
                    key or "#",
                    f"unknown metadata line {line!r}; metadata lines "
                    f"read '# key: value' with key one of {', '.join(_CSV_META_KEYS)}",
                )
            )
        elif key in meta and key != "source_notes":
            first = meta[key][0][0]
            found.append(_At(at + 1, key, f"duplicate metadata line (first in row {first})"))
        else:
            meta.setdefault(key, []).append((at + 1, value.strip()))
    return meta, None


def _csv_header(meta: _Meta, found: list[_At]) -> tuple[_Header, bool]:
    """The header from the metadata, and whether the format line names this format and version."""
    count = len(found)
    row, value = meta.get("format", [(1, "")])[0]
    name, _, version = value.partition(" ")
    version = version.strip()
    problem = _format_problem(name, int(version) if _INT_RE.fullmatch(version) else version)
    if "format" not in meta or not version:
        got = f", got {value!r}" if value else ""
        problem = (
            f"expected the metadata line '# format: {FORMAT_NAME} {FORMAT_VERSION}'{got}: "
            f"is this a {FORMAT_NAME} file?"
        )
    if problem is not None:
        found.append(_At(row, "format", problem))
    teeth = [_csv_meta_int(meta, key, found) for key in ("teeth_pinion", "teeth_gear")]
    factors = _csv_units(meta, found)
    text = {key: [v for _, v in meta.get(key, [])] for key in _CSV_META_KEYS}
    source = LtcaSource(
        "".join(text["source_tool"]),
        "".join(text["source_version"]),
        "\n".join(text["source_notes"]),
    )
    return _Header(teeth[0], teeth[1], factors, source, ok=len(found) == count), problem is None


def _csv_meta_int(meta: _Meta, key: str, found: list[_At]) -> int | None:
    row, value = meta.get(key, [(1, "")])[0]
    if key not in meta:
        found.append(_At(row, key, f"missing metadata line '# {key}: <integer>'"))
    elif not _INT_RE.fullmatch(value):
        found.append(_At(row, key, f"{key} must be an integer, got {value!r}"))
    else:
        return int(value)
    return None


def _csv_units(meta: _Meta, found: list[_At]) -> dict[str, float]:
    """Parse ``# units: length=m, area=m^2, ...``."""
    if "units" not in meta:
        example = ", ".join(f"{q}={u}" for q, u in SI_UNITS.items())
        found.append(_At(1, "units", f"missing metadata line '# units: {example}'"))
        return dict.fromkeys(UNITS, 1.0)
    row, value = meta["units"][0]
    units: dict[str, str] = {}
    for item in value.split(","):
        quantity, sep, unit = (part.strip() for part in item.partition("="))
        if not sep or quantity in units:
            found.append(
                _At(
                    row,
                    "units",
                    "units read 'quantity=unit, ...' with each quantity "
                    f"once, got {item.strip()!r}",
                )
            )
        units[quantity] = unit
    factors, problems = _unit_factors(units)
    found += [_At(row, "units", message) for _, message in problems]
    return factors


def _csv_fields(line: str) -> list[str]:
    """The stripped fields of one line (quotes allowed; a field cannot span lines)."""
    fields = next(csv.reader([line])) if '"' in line else line.split(",")
    return [field.strip() for field in fields] if " " in line or "\t" in line else fields


def _csv_columns(line: str, row: int, found: list[_At]) -> list[str] | None:
    """The column names, or None if the header row is unusable."""
    count = len(found)
    names = _csv_fields(line)
    for k, name in enumerate(names):
        if name not in _CSV_COLUMNS:
            found.append(
                _At(
                    row, name, f"unknown column {name!r}; the columns are {', '.join(_CSV_COLUMNS)}"
                )
            )
        elif name in names[:k]:
            found.append(_At(row, name, "duplicate column"))
    found += [
        _At(row, name, "missing required column") for name in _CSV_REQUIRED if name not in names
    ]
    if "force" not in names and not {"pressure", "area"} <= set(names):
        found.append(_At(row, "force", "no force column: give force, or pressure and area"))
    return names if len(found) == count else None


def _csv_table(
    lines: Sequence[str],
    header_at: int,
    columns: Sequence[str],
    factors: Mapping[str, float],
    found: list[_At],
) -> _Table:
    """Parse every data row, column by column, reporting each bad value."""
    rows: list[int] = []
    fields: list[list[str] | None] = []
    for at in range(header_at + 1, len(lines)):
        line = lines[at]
        if not line.strip():
            continue
        rows.append(at + 1)
        values = None if line.startswith("#") else _csv_fields(line)
        if values is None:
            found.append(_At(at + 1, columns[0], "metadata lines must come before the header row"))
        elif len(values) != len(columns):
            found.append(
                _At(
                    at + 1,
                    columns[min(len(values), len(columns) - 1)],
                    f"the row has {len(values)} fields, the header has {len(columns)}",
                )
            )
            values = None
        fields.append(values)
    position = {name: k for k, name in enumerate(columns)}
    parsed = {}
    for name in _CSV_COLUMNS:
        k = position.get(name)
        strings = [""] * len(fields) if k is None else [None if f is None else f[k] for f in fields]
        parsed[name] = _csv_column(name, strings, rows, factors, found)
    return _Table(
        np.array(rows, dtype=np.int64),
        {k: v for k, (v, _) in parsed.items()},
        {k: ok for k, (_, ok) in parsed.items()},
    )


def _csv_column(
    name: str,
    strings: Sequence[str | None],
    rows: Sequence[int],
    factors: Mapping[str, float],
    found: list[_At],
) -> tuple[FloatArray, BoolArray]:
    """One column as floats (NaN where empty or bad) and where it parsed (None: unusable row)."""
    quantity = _CSV_FLOATS.get(name)
    factor = 1.0 if quantity is None else factors[quantity]
    values, ok = _csv_fast_column(name, strings), np.ones(len(strings), dtype=np.bool_)
    if values is not None:
        return values * factor, ok
    values = np.full(len(strings), np.nan)
    for k, (text, row) in enumerate(zip(strings, rows, strict=True)):
        if text is None or (text == "" and name in _CSV_OPTIONAL):
            ok[k] = text is not None
            continue
        value, error = _parse_value(name, text)
        if error is None:
            values[k] = value * factor
        else:
            found.append(_At(row, name, error))
            ok[k] = False
    return values, ok


def _csv_fast_column(name: str, strings: Sequence[str | None]) -> FloatArray | None:
    """The whole column at once where every entry is well formed (the usual case), else None."""
    if not strings or None in strings or "" in strings:
        return None
    texts = [t for t in strings if t is not None]
    if name == "flank":
        codes = {flank: float(code) for code, flank in enumerate(FLANKS)}
        return np.array([codes[t] for t in texts]) if set(texts) <= codes.keys() else None
    pattern = _INT_COLUMN_RE if name in _CSV_INTS else _FLOAT_COLUMN_RE
    if not pattern.fullmatch("\n".join(texts)):
        return None
    values = np.array([float(t) for t in texts])
    if name in _CSV_INTS and (
        (np.abs(values) >= _INT_LIMIT).any() or (_CSV_INTS[name] and (values < 0).any())
    ):
        return None
    return values if np.isfinite(values).all() else None


def _parse_value(name: str, text: str) -> tuple[float, str | None]:
    """A CSV field of column ``name`` as a number (flank as its code), or an error message."""
    if text == "":
        return math.nan, "missing value"
    if name == "flank":
        return (FLANKS.index(text), None) if text in FLANKS else (math.nan, _flank_error(text))
    if name in _CSV_INTS:
        return _parse_int(text, nonnegative=_CSV_INTS[name])
    if not _FLOAT_RE.fullmatch(text):
        if text.lstrip("+-").lower() in ("nan", "inf", "infinity"):
            return math.nan, f"{text!r} is not finite (NaN and infinity are not allowed)"
        return math.nan, f"{text!r} is not a number"
    value = float(text)
    if not math.isfinite(value):
        return math.nan, f"{text!r} is not finite (out of range)"
    return value, None


def _flank_error(value: object) -> str:
    shown = repr(value) if isinstance(value, str) else _brief(value)
    return f"flank must be 'drive' or 'coast', got {shown}"


def _parse_int(text: str, nonnegative: bool) -> tuple[int, str | None]:
    if not _INT_RE.fullmatch(text) or abs(int(text)) >= _INT_LIMIT:
        return 0, f"{text!r} is not an integer"
    if nonnegative and int(text) < 0:
        return 0, f"{text} is negative; it must be a non-negative integer"
    return int(text), None


def _csv_cases(
    table: _Table, header_row: int, found: list[_At]
) -> tuple[list[_RawCase], list[_CsvIndex]]:
    """Group the rows into load cases by their load_case value, which must run 0..m-1."""
    if table.rows.size == 0:
        found.append(_At(header_row + 1, "load_case", "no data rows: the file has no cells"))
        return [], []
    known = table.ok["load_case"]
    ids = np.where(known, table.values["load_case"], -1).astype(np.int64)
    m = int(ids.max()) + 1
    found += [
        _At(
            int(table.rows[0]),
            "load_case",
            f"load case {i} has no cells (load_case values must run 0..{m - 1} without gaps)",
        )
        for i in range(m)
        if not (ids == i).any()
    ]
    cases, index = [], []
    for i in range(m):
        case, ix = _csv_case(table, np.flatnonzero(ids == i), i, found)
        cases.append(replace(case, clean=case.clean and bool(known.all())))
        index.append(ix)
    return cases, index


def _csv_case(table: _Table, sel: IntArray, i: int, found: list[_At]) -> tuple[_RawCase, _CsvIndex]:
    """Load case ``i`` from its rows ``sel``; repeated per-case/roll/pair values must agree."""
    count = len(found)
    rows = table.rows[sel]
    col = {name: values[sel] for name, values in table.values.items()}
    ok = {name: mask[sel] for name, mask in table.ok.items()}
    ri = np.where(ok["roll_index"], col["roll_index"], -1).astype(np.int64)
    pair = _as_int(col["pair"])
    pairs = np.unique(pair[ok["pair"]])
    index = _CsvIndex(rows, ri, pair, pairs)
    if sel.size == 0:
        return _RawCase(), index
    keys = np.stack([ri, pair], axis=1)
    where = f"load case {i}"
    torque = _csv_agreed(rows, keys[:, :0], col, ok, "pinion_torque", where, found)
    angles = _csv_agreed(rows, keys[:, :1], col, ok, "roll_angle", where, found)
    te_loaded = _csv_agreed(rows, keys[:, :1], col, ok, "te_loaded", where, found)
    te0 = _csv_agreed(rows, keys, col, ok, "te_unloaded", where, found)
    n_roll = int(ri.max()) + 1
    missing = [str(k) for k in range(n_roll) if not (ri == k).any()]
    if missing:
        found.append(
            _At(
                int(rows[0]),
                "roll_index",
                f"missing roll angles: roll_index {', '.join(missing)} absent in load case {i}",
            )
        )
    cells = _RawCells(
        ri,
        pair,
        _as_int(col["flank"]),
        np.stack([col["x"], col["y"], col["z"]], axis=1),
        np.stack([col["nx"], col["ny"], col["nz"]], axis=1),
        col["force"],
        col["pressure"],
        col["area"],
        np.logical_and.reduce([ok[name] for name in _CSV_CELL_COLUMNS]),
    )
    if len(found) > count or not all(mask.all() for mask in ok.values()):
        return _RawCase(cells=cells), index
    te_unloaded = np.full((n_roll, pairs.size), np.nan)
    for (k, p), v in te0.items():
        te_unloaded[k, np.searchsorted(pairs, p)] = v
    per_roll = [(angles[(k,)], te_loaded[(k,)]) for k in range(n_roll)]
    return _RawCase(
        torque[()],
        np.array([a for a, _ in per_roll]),
        np.array([t for _, t in per_roll]),
        pairs,
        te_unloaded,
        cells,
        True,
    ), index


def _csv_agreed(
    rows: IntArray,
    keys: IntArray,
    col: Mapping[str, FloatArray],
    ok: Mapping[str, BoolArray],
    name: str,
    where: str,
    found: list[_At],
) -> dict[tuple[int, ...], float]:
    """Column ``name``'s value per key (roll_index[, pair]), from its first row; reports the rows
    that disagree."""
    key_names = ("roll_index", "pair")[: keys.shape[1]]
    usable = np.logical_and.reduce([ok[name], *(ok[k] for k in key_names)])
    first: dict[tuple[int, ...], tuple[float, int]] = {}
    for key, value, good, row in zip(
        map(tuple, keys.tolist()), col[name].tolist(), usable.tolist(), rows.tolist(), strict=True
    ):
        if not good:
            continue
        if key not in first:
            first[key] = (value, row)
        elif value != first[key][0]:
            what = "".join(f"{k} {v}, " for k, v in zip(key_names, key, strict=True))
            found.append(
                _At(
                    row,
                    name,
                    f"{name} {value!r} differs from {first[key][0]!r} given in "
                    f"row {first[key][1]} for {what}{where}",
                )
            )
    return {key: value for key, (value, _) in first.items()}


def _csv_locate(issue: _Issue, index: Sequence[_CsvIndex], meta_rows: Mapping[str, int]) -> _At:
    """The CSV row and column an in-memory issue came from."""
    if issue.load_case is None:
        key = issue.field.replace(".", "_")
        return _At(meta_rows.get(key, 1), key, issue.message)
    ix, at, column = index[issue.load_case], issue.index, _CSV_COLUMN_OF[issue.field]
    if issue.field.startswith("cells.") and at:
        return _At(int(ix.rows[at[0]]), column, issue.message)
    mask = np.ones(ix.rows.size, dtype=np.bool_)
    if issue.field in ("roll_angles", "te_loaded", "te_unloaded") and at:
        mask &= ix.roll_index == at[0]
    if issue.field in ("pairs", "te_unloaded") and at:
        mask &= ix.pair == ix.pairs[at[-1]]
    hits = np.flatnonzero(mask)
    return _At(int(ix.rows[hits[0] if hits.size else 0]), column, issue.message)


# --------------------------------------------------------------------------------------------
# JSON
# --------------------------------------------------------------------------------------------


def dumps_json(data: LtcaData) -> str:
    """Write LTCA data as ``hypodyn-ltca`` JSON.

    Parameters
    ----------
    data : LtcaData
        Valid data (see :func:`validate`). Floats are written with ``repr`` (exact round trip),
        the NaN entries of ``te_unloaded`` as ``null``, ``cells.area`` only where present.

    Returns
    -------
    str
        The JSON text: objects indented, each array of numbers on one line.

    Raises
    ------
    LtcaFormatError
        If ``data`` is invalid.
    """
    _raise_invalid(data)
    src = data.source
    doc = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "teeth_pinion": data.teeth_pinion,
        "teeth_gear": data.teeth_gear,
        "units": dict(SI_UNITS),
        "source": {"tool": src.tool, "version": src.version, "notes": src.notes},
        "load_cases": [_json_case_doc(lc) for lc in data.load_cases],
    }
    return _json_text(doc) + "\n"


def _json_case_doc(lc: LtcaLoadCase) -> dict[str, object]:
    c = lc.cells
    cells: dict[str, object] = {
        "roll_index": c.roll_index.tolist(),
        "pair": c.pair.tolist(),
        "flank": [FLANKS[f] for f in c.flank.tolist()],
        "position": c.position.tolist(),
        "normal": c.normal.tolist(),
        "force": c.force.tolist(),
    }
    if c.area is not None:
        cells["area"] = c.area.tolist()
    return {
        "pinion_torque": lc.pinion_torque,
        "roll_angles": lc.roll_angles.tolist(),
        "te_loaded": lc.te_loaded.tolist(),
        "pairs": lc.pairs.tolist(),
        "te_unloaded": [
            [None if math.isnan(v) else v for v in row] for row in lc.te_unloaded.tolist()
        ],
        "cells": cells,
    }


def _json_text(value: object, indent: str = "") -> str:
    """JSON with objects (and lists of objects) indented, other values on one line."""
    inner = indent + "  "
    if isinstance(value, dict) and any(isinstance(v, dict | list) for v in value.values()):
        items = [f"{inner}{json.dumps(k)}: {_json_text(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        return "[\n" + ",\n".join(inner + _json_text(v, inner) for v in value) + "\n" + indent + "]"
    return json.dumps(value, allow_nan=False, ensure_ascii=False)


class _JsonObject(dict[str, Any]):
    """A parsed JSON object that remembers the keys given more than once."""

    duplicates: tuple[str, ...] = ()


def _json_object(pairs: list[tuple[str, Any]]) -> _JsonObject:
    obj = _JsonObject(pairs)
    keys = [k for k, _ in pairs]
    obj.duplicates = tuple(sorted({k for k in keys if keys.count(k) > 1}))
    return obj


def _brief(value: object) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _join(field: str, key: str) -> str:
    return f"{field}.{key}" if field else key


class _JsonReader:
    """Typed extraction of JSON values; each problem is recorded with its path."""

    def __init__(self, load_case: int | None = None) -> None:
        self.load_case = load_case
        self.issues: list[_Issue] = []

    def flag(self, field: str, message: str, *index: int) -> None:
        self.issues.append(_Issue(message, field, self.load_case, index))

    def mapping(self, value: object, field: str) -> Mapping[str, Any] | None:
        """``value`` if it is an object (duplicate keys reported), else None."""
        if not isinstance(value, dict):
            self.flag(field, f"expected an object, got {_brief(value)}")
            return None
        for key in getattr(value, "duplicates", ()):
            self.flag(_join(field, key), f"duplicate key {key!r}")
        return value

    def keys(
        self, value: object, field: str, required: Sequence[str], optional: Sequence[str] = ()
    ) -> Mapping[str, Any] | None:
        """``value`` as an object; unknown and missing keys are reported."""
        obj = self.mapping(value, field)
        if obj is None:
            return None
        expected = ", ".join((*required, *optional))
        for key in obj:
            if key not in required and key not in optional:
                self.flag(_join(field, key), f"unknown key {key!r}; the keys are {expected}")
        for key in required:
            if key not in obj:
                self.flag(_join(field, key), f"missing key {key!r}")
        return obj

    def number(self, value: object, field: str, factor: float, *index: int) -> float:
        """A finite number, times ``factor``; NaN (and a problem) otherwise."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.flag(field, f"expected a number, got {_brief(value)}", *index)
            return math.nan
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            self.flag(
                field, f"{_brief(value)} is not finite (NaN and infinity are not allowed)", *index
            )
            return math.nan
        return number * factor

    def integer(self, value: object, field: str, nonnegative: bool, *index: int) -> int | None:
        if not isinstance(value, int) or isinstance(value, bool) or abs(value) >= _INT_LIMIT:
            self.flag(field, f"expected an integer, got {_brief(value)}", *index)
        elif nonnegative and value < 0:
            self.flag(field, f"{value} is negative; it must be a non-negative integer", *index)
        else:
            return value
        return None

    def text(self, value: object, field: str) -> str:
        if isinstance(value, str):
            return value
        self.flag(field, f"expected a string, got {_brief(value)}")
        return ""

    def array(
        self, value: object, field: str, parse: Callable[[object, int], float | list[float]]
    ) -> tuple[FloatArray, BoolArray] | None:
        """A list whose entries ``parse`` reads; the values and which entries parsed."""
        if not isinstance(value, list):
            self.flag(field, f"expected a list, got {_brief(value)}")
            return None
        count = len(self.issues)
        out = np.array([parse(item, k) for k, item in enumerate(value)], dtype=np.float64)
        ok = np.ones(len(value), dtype=np.bool_)
        ok[[x.index[0] for x in self.issues[count:]]] = False
        return out, ok

    def floats(
        self, value: object, field: str, factor: float, nullable: bool = False
    ) -> tuple[FloatArray, BoolArray] | None:
        """Numbers (``null`` → NaN where ``nullable``) times ``factor``."""

        def parse(item: object, k: int) -> float:
            return math.nan if item is None and nullable else self.number(item, field, factor, k)

        return self.array(value, field, parse)

    def vectors(
        self, value: object, field: str, factor: float
    ) -> tuple[FloatArray, BoolArray] | None:
        """[x, y, z] triples times ``factor``, shape (n, 3)."""

        def parse(item: object, k: int) -> list[float]:
            if isinstance(item, list) and len(item) == 3:
                return [self.number(x, field, factor, k, c) for c, x in enumerate(item)]
            self.flag(field, f"expected [x, y, z], got {_brief(item)}", k)
            return [math.nan] * 3

        read = self.array(value, field, parse)
        return None if read is None else (read[0].reshape(-1, 3), read[1])

    def ints(
        self, value: object, field: str, nonnegative: bool = False
    ) -> tuple[FloatArray, BoolArray] | None:
        """Integers, as exact floats (|v| < 2**53); NaN where bad."""

        def parse(item: object, k: int) -> float:
            number = self.integer(item, field, nonnegative, k)
            return math.nan if number is None else number

        return self.array(value, field, parse)

    def flanks(self, value: object, field: str) -> tuple[FloatArray, BoolArray] | None:
        """Flank names as their codes."""

        def parse(item: object, k: int) -> float:
            if isinstance(item, str) and item in FLANKS:
                return FLANKS.index(item)
            self.flag(field, _flank_error(item), k)
            return math.nan

        return self.array(value, field, parse)


def loads_json(text: str, design: Design | None = None) -> LtcaData:
    """Read and validate ``hypodyn-ltca`` JSON text.

    Parameters
    ----------
    text : str
        The whole file (a leading BOM is accepted).
    design : Design, optional
        Enables the checks against the design (see :func:`validate`).

    Returns
    -------
    LtcaData
        Load cases sorted by ascending pinion torque, in SI units.

    Raises
    ------
    LtcaFormatError
        Listing every problem, each located by its JSON path such as
        ``"load_cases[0].cells.normal[17]"`` (``"line L, column C"`` for invalid JSON syntax).
    """
    try:
        doc = json.loads(text.removeprefix("\ufeff"), object_pairs_hook=_json_object)
    except json.JSONDecodeError as err:
        location = f"line {err.lineno}, column {err.colno}"
        raise LtcaFormatError([Problem(location, f"invalid JSON: {err.msg}")]) from None
    reader = _JsonReader()
    top = reader.keys(doc, "", _JSON_TOP_KEYS)
    if top is None or not _json_format_ok(top, reader):
        raise LtcaFormatError(_json_problems(reader.issues))
    header = _json_header(top, reader)
    cases = [
        _json_case(item, i, header.factors, reader)
        for i, item in enumerate(_json_load_cases(top, reader))
    ]
    built, issues = _check_raw(cases, header, design)
    if reader.issues or issues:
        raise LtcaFormatError(_json_problems(reader.issues + issues))
    return _make_data(header, built)


def _json_problems(issues: Sequence[_Issue]) -> list[Problem]:
    return [Problem(x.path, x.message) for x in issues]


def _json_format_ok(top: Mapping[str, Any], reader: _JsonReader) -> bool:
    if "format" not in top or "version" not in top:
        return False
    problem = _format_problem(top["format"], top["version"])
    if problem is not None:
        reader.flag("format" if top["format"] != FORMAT_NAME else "version", problem)
    return problem is None


def _json_load_cases(top: Mapping[str, Any], reader: _JsonReader) -> list[Any]:
    value = top.get("load_cases", [])
    if not isinstance(value, list):
        reader.flag("load_cases", f"expected a list, got {_brief(value)}")
        return []
    if not value and "load_cases" in top:
        reader.flag("load_cases", "no load cases")
    return value


def _json_header(top: Mapping[str, Any], reader: _JsonReader) -> _Header:
    count = len(reader.issues)
    teeth = [
        reader.integer(top[k], k, False) if k in top else None
        for k in ("teeth_pinion", "teeth_gear")
    ]
    factors = dict.fromkeys(UNITS, 1.0)
    units = reader.mapping(top["units"], "units") if "units" in top else None
    if units is not None:
        declared = {q: reader.text(u, f"units.{q}") for q, u in units.items()}
        factors, problems = _unit_factors(declared)
        for q, message in problems:
            reader.flag(f"units.{q}", message)
    source = (
        reader.keys(top["source"], "source", (), ("tool", "version", "notes"))
        if "source" in top
        else None
    )
    tool, version, notes = (
        reader.text(source[k], f"source.{k}") if source and k in source else ""
        for k in ("tool", "version", "notes")
    )
    return _Header(
        teeth[0],
        teeth[1],
        factors,
        LtcaSource(tool, version, notes),
        ok=len(reader.issues) == count,
    )


def _json_case(
    value: object, i: int, factors: Mapping[str, float], reader: _JsonReader
) -> _RawCase:
    r = _JsonReader(load_case=i)
    doc = r.keys(value, "", _JSON_CASE_KEYS)
    case = _RawCase() if doc is None else _json_case_fields(doc, factors, r)
    reader.issues += r.issues
    return replace(case, clean=case.clean and not r.issues)


def _json_case_fields(
    doc: Mapping[str, Any], factors: Mapping[str, float], r: _JsonReader
) -> _RawCase:
    torque = (
        r.number(doc["pinion_torque"], "pinion_torque", factors["torque"])
        if "pinion_torque" in doc
        else None
    )
    roll = (
        r.floats(doc["roll_angles"], "roll_angles", factors["roll_angle"])
        if "roll_angles" in doc
        else None
    )
    te = r.floats(doc["te_loaded"], "te_loaded", factors["te"]) if "te_loaded" in doc else None
    pairs = r.ints(doc["pairs"], "pairs") if "pairs" in doc else None
    if roll is not None and te is not None and te[0].size != roll[0].size:
        r.flag("te_loaded", f"has {te[0].size} values, roll_angles has {roll[0].size}")
    te0 = None
    if "te_unloaded" in doc and roll is not None and pairs is not None:
        te0 = _json_te_unloaded(doc["te_unloaded"], (roll[0].size, pairs[0].size), factors["te"], r)
    cells = _json_cells(doc["cells"], factors, r) if "cells" in doc else None
    parts = (torque, roll, te, pairs, te0, cells)
    return _RawCase(
        torque,
        None if roll is None else roll[0],
        None if te is None else te[0],
        None if pairs is None else _as_int(pairs[0]),
        te0,
        cells,
        clean=all(part is not None for part in parts),
    )


def _json_te_unloaded(
    value: object, shape: tuple[int, int], factor: float, r: _JsonReader
) -> FloatArray | None:
    """te_unloaded: n_roll lists of n_pairs numbers or nulls."""
    if not isinstance(value, list) or len(value) != shape[0]:
        what = f"{len(value)} rows" if isinstance(value, list) else _brief(value)
        r.flag("te_unloaded", f"expected {shape[0]} rows (one per roll angle), got {what}")
        return None
    out = np.full(shape, np.nan)
    for k, row in enumerate(value):
        entries = r.floats(row, f"te_unloaded[{k}]", factor, nullable=True)
        if entries is not None and entries[0].size != shape[1]:
            r.flag(f"te_unloaded[{k}]", f"has {entries[0].size} values, pairs has {shape[1]}")
        elif entries is not None:
            out[k] = entries[0]
    return out


def _json_cells(value: object, factors: Mapping[str, float], r: _JsonReader) -> _RawCells | None:
    doc = r.keys(value, "cells", _JSON_CELL_KEYS, _CSV_OPTIONAL)
    if doc is None or not all(k in doc for k in _JSON_CELL_KEYS):
        return None
    if "force" not in doc and not ("pressure" in doc and "area" in doc):
        r.flag("cells", "no force: give cells.force, or cells.pressure and cells.area")
        return None
    parts = {
        "roll_index": r.ints(doc["roll_index"], "cells.roll_index", nonnegative=True),
        "pair": r.ints(doc["pair"], "cells.pair"),
        "flank": r.flanks(doc["flank"], "cells.flank"),
        "position": r.vectors(doc["position"], "cells.position", factors["length"]),
        "normal": r.vectors(doc["normal"], "cells.normal", 1.0),
        **{
            k: r.floats(doc[k], f"cells.{k}", factors[k], nullable=True)
            for k in _CSV_OPTIONAL
            if k in doc
        },
    }
    arrays = {k: v for k, v in parts.items() if v is not None}
    if len(arrays) < len(parts):
        return None
    n = arrays["roll_index"][0].shape[0]
    for k, (values, _) in arrays.items():
        if values.shape[0] != n:
            r.flag(f"cells.{k}", f"has {values.shape[0]} entries, cells.roll_index has {n}")
    if any(values.shape[0] != n for values, _ in arrays.values()):
        return None
    absent = (np.full(n, np.nan), np.ones(n, dtype=np.bool_))
    f, p, a = (arrays.get(k, absent)[0] for k in _CSV_OPTIONAL)
    parsed = np.logical_and.reduce([ok for _, ok in arrays.values()])
    return _RawCells(
        _as_int(arrays["roll_index"][0]),
        _as_int(arrays["pair"][0]),
        _as_int(arrays["flank"][0]),
        arrays["position"][0],
        arrays["normal"][0],
        f,
        p,
        a,
        parsed,
    )


def _as_int(values: FloatArray) -> IntArray:
    """Exact integer floats as int64 (NaN placeholders → 0)."""
    return np.nan_to_num(values).astype(np.int64)
