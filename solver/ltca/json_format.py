"""The JSON form of ``hypodyn-ltca`` 1: :func:`dumps_json` and :func:`loads_json`.

Specification: ``docs/ltca-format.md``. A file is one object: ``format``, ``version``, the tooth
counts, ``units``, ``source`` and ``load_cases``, each load case an object of arrays
(``roll_angles`` and ``te_loaded``: n_roll numbers; ``pairs``: ascending integers;
``te_unloaded``: n_roll rows of one number or ``null`` per pair; ``cells``: parallel arrays, with
``position`` and ``normal`` as [x, y, z] triples). Values are in the declared units and are
converted to SI on reading; the writer declares SI units and writes floats with ``repr`` (exact
round trip). Every problem is located by its JSON path, such as
``"load_cases[0].cells.normal[17]"`` (``"line L, column C"`` for invalid JSON syntax).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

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
    _brief,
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

__all__ = ["dumps_json", "loads_json"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

#: Deepest nesting of arrays and objects accepted; the format itself needs 6 (a position).
MAX_JSON_DEPTH = 16
#: A JSON string, escapes included (to blank out brackets inside strings).
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')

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
    text = text.removeprefix("\ufeff")
    too_deep = _depth_problem(text)
    if too_deep is not None:
        raise LtcaFormatError([too_deep])
    try:
        doc = json.loads(text, object_pairs_hook=_json_object)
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


def _depth_problem(text: str) -> Problem | None:
    """A problem where arrays and objects nest deeper than MAX_JSON_DEPTH (located at the first
    bracket too deep), else None; linear time, before the parser could exhaust the stack."""
    if text.count("[") + text.count("{") <= MAX_JSON_DEPTH:
        return None
    blanked = _JSON_STRING.sub(lambda m: " " * len(m.group()), text)
    chars = np.frombuffer(blanked.encode("utf-32-le"), dtype=np.uint32)
    steps = np.isin(chars, (ord("["), ord("{"))).astype(np.int64) - np.isin(
        chars, (ord("]"), ord("}"))
    )
    deep = np.flatnonzero(np.cumsum(steps) > MAX_JSON_DEPTH)
    if deep.size == 0:
        return None
    at = int(deep[0])
    line = text.count("\n", 0, at) + 1
    column = at - text.rfind("\n", 0, at)
    return Problem(
        f"line {line}, column {column}",
        f"invalid JSON: arrays and objects nested more than {MAX_JSON_DEPTH} levels deep "
        "(a hypodyn-ltca file needs 6)",
    )


def _json_problems(issues: Sequence[_Issue]) -> list[Problem]:
    return [x.problem() for x in issues]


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
    doc = r.keys(value, "cells", _JSON_CELL_KEYS, _FORCE_FIELDS)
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
            for k in _FORCE_FIELDS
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
    f, p, a = (arrays.get(k, absent)[0] for k in _FORCE_FIELDS)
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
