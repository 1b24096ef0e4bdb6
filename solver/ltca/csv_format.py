"""The CSV form of ``hypodyn-ltca`` 1: :func:`dumps_csv` and :func:`loads_csv`.

Specification: ``docs/ltca-format.md``. A file is ``# key: value`` metadata lines (format, tooth
counts, units, source), one header row naming the columns, then one row per contact cell; the
values of a load case (``pinion_torque``), of a roll angle (``roll_angle``, ``te_loaded``) and of
a pair at a roll angle (``te_unloaded``) are repeated on each of its rows and must agree. Values
are in the units of the ``# units:`` line and are converted to SI on reading; the writer declares
SI units and writes floats with ``repr`` (exact round trip). Every problem is located as
``"row R, column C"`` (R: 1-based line of the file; C: the column name, or the metadata key on a
metadata line), including those found by :mod:`solver.ltca.validation` in memory.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.errors import LtcaFormatError, Problem
from solver.ltca._reading import (
    _FORCE_FIELDS,
    _INT_LIMIT,
    SI_UNITS,
    UNITS,
    _as_int,
    _check_raw,
    _flank_error,
    _format_problem,
    _Header,
    _make_data,
    _RawCase,
    _RawCells,
    _unit_factors,
)
from solver.ltca.data import FLANKS, FORMAT_NAME, FORMAT_VERSION, LtcaData, LtcaLoadCase, LtcaSource
from solver.ltca.validation import _Issue, _raise_invalid

__all__ = ["dumps_csv", "loads_csv"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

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
_CSV_OPTIONAL = _FORCE_FIELDS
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
_FLOAT = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_FLOAT_RE = re.compile(_FLOAT)
_FLOAT_COLUMN_RE = re.compile(rf"(?:{_FLOAT}\n)*{_FLOAT}")
_INT_RE = re.compile(r"[+-]?\d+")
_INT_COLUMN_RE = re.compile(r"(?:[+-]?\d+\n)*[+-]?\d+")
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
    if issue.other is not None:
        issue = replace(issue, message=issue.worded(f"row {int(ix.rows[issue.other])}"))
    if issue.field.startswith("cells.") and at:
        return _At(int(ix.rows[at[0]]), column, issue.message)
    mask = np.ones(ix.rows.size, dtype=np.bool_)
    if issue.field in ("roll_angles", "te_loaded", "te_unloaded") and at:
        mask &= ix.roll_index == at[0]
    if issue.field in ("pairs", "te_unloaded") and at:
        mask &= ix.pair == ix.pairs[at[-1]]
    hits = np.flatnonzero(mask)
    return _At(int(ix.rows[hits[0] if hits.size else 0]), column, issue.message)
