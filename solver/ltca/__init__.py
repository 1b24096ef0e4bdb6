"""Loaded tooth contact analysis (LTCA): in-memory data, its file format, the built-in LTCA.

Package map:

* ``data``: :class:`LtcaData`, :class:`LtcaLoadCase`, :class:`ContactCells`, :class:`LtcaSource`:
  contact cells per load case and roll angle, with the conventions of ``docs/ltca-format.md``;
* ``format``: public entry point of the neutral file format ``hypodyn-ltca`` 1: :func:`loads`
  (sniffs CSV vs JSON) and the re-exports of the four modules below;
* ``validation``: :func:`validate`, the semantic checks on in-memory data, and their tolerances;
* ``csv_format``: :func:`dumps_csv` and :func:`loads_csv`, the CSV form;
* ``json_format``: :func:`dumps_json` and :func:`loads_json`, the JSON form;
* ``_reading``: what both readers share: the accepted units, the raw form of what was read and its
  assembly into checked load cases;
* ``builtin``: :func:`generate_ltca` (contact cells, ease-off, load sharing) and
  :func:`load_case_summary`, the built-in LTCA of ``docs/builtin-ltca.md``;
* ``builtin_geometry``: :func:`ltca_geometry` and :class:`BuiltinGeometry`, the blank geometry of
  the built-in LTCA (mean point, conjugate normals, contact zone, contact ratios, stiffness).

The names of ``builtin`` (which needs scipy) are imported on first use, so importing the data or
the file format does not import scipy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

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
from solver.ltca.format import dumps_csv, dumps_json, loads, loads_csv, loads_json, validate

if TYPE_CHECKING:
    from solver.ltca.builtin import (
        BuiltinGeometry,
        LoadCaseSummary,
        generate_ltca,
        load_case_summary,
        ltca_geometry,
    )

__all__ = [
    "COAST",
    "DRIVE",
    "FLANKS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "BuiltinGeometry",
    "ContactCells",
    "LoadCaseSummary",
    "LtcaData",
    "LtcaLoadCase",
    "LtcaSource",
    "dumps_csv",
    "dumps_json",
    "generate_ltca",
    "load_case_summary",
    "loads",
    "loads_csv",
    "loads_json",
    "ltca_geometry",
    "validate",
]

#: Names re-exported from :mod:`solver.ltca.builtin`, imported on first access.
_BUILTIN = frozenset(
    {"BuiltinGeometry", "LoadCaseSummary", "generate_ltca", "load_case_summary", "ltca_geometry"}
)


def __getattr__(name: str) -> object:
    """The names of :mod:`solver.ltca.builtin`, imported on first access (PEP 562)."""
    if name in _BUILTIN:
        return getattr(importlib.import_module("solver.ltca.builtin"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
