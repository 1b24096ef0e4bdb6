"""What the CSV and JSON readers of ``hypodyn-ltca`` 1 share (``docs/ltca-format.md``).

Both readers turn a file into the same raw form: a :class:`_Header` (tooth counts, the factor to
SI of each declared unit, the source) and one :class:`_RawCase` per load case, whose
:class:`_RawCells` hold the cells as read (NaN where force, pressure or area is not given; a mask
of the cells whose every value parsed). :func:`_check_raw` assembles the force of each cell
(force, or pressure × area), builds the load cases that read cleanly and checks them with
:mod:`solver.ltca.validation` (only the per-cell checks where a load case did not read cleanly),
so both formats are held to the same rules and report the same messages. Also here: the accepted
units :data:`UNITS` and :data:`SI_UNITS` (re-exported by :mod:`solver.ltca.format`), the
format-line check and the small parsing helpers both readers use.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.ltca.data import (
    FORMAT_NAME,
    FORMAT_VERSION,
    ContactCells,
    LtcaData,
    LtcaLoadCase,
    LtcaSource,
)
from solver.ltca.validation import (
    FORCE_RTOL,
    _cell_issues,
    _flag,
    _header_issues,
    _Issue,
    _load_case_issues,
    _pitch,
    _tagged,
    _torque_issues,
)

__all__ = ["SI_UNITS", "UNITS"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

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

#: The optional cell fields, any of which gives the force (CSV columns, keys of a JSON ``cells``).
_FORCE_FIELDS = ("force", "pressure", "area")
_INT_LIMIT = 2**53  # integers travel as exact float64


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


def _brief(value: object) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _flank_error(value: object) -> str:
    shown = repr(value) if isinstance(value, str) else _brief(value)
    return f"flank must be 'drive' or 'coast', got {shown}"


def _as_int(values: FloatArray) -> IntArray:
    """Exact integer floats as int64 (NaN placeholders → 0)."""
    return np.nan_to_num(values).astype(np.int64)
