"""The neutral LTCA file format ``hypodyn-ltca`` version 1, as CSV and as JSON.

The specification, written for LTCA vendors, is ``docs/ltca-format.md``; this module is the public
entry point of its implementation. Functions take and return the *text* of a file (the solver does
no file access):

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

The implementation is split by concern; this module defines :func:`loads` and re-exports the
public names of the others:

* :mod:`solver.ltca.validation`: :func:`validate` and its tolerances (``NORMAL_TOLERANCE``,
  ``ROLL_GRID_RTOL``, ``FORCE_RTOL``, ``TORQUE_RTOL``, ``POSITION_RANGE_FACTOR``);
* :mod:`solver.ltca.csv_format`: :func:`dumps_csv` and :func:`loads_csv`;
* :mod:`solver.ltca.json_format`: :func:`dumps_json` and :func:`loads_json`;
* :mod:`solver.ltca._reading`: what both readers share: the accepted units ``UNITS`` and
  ``SI_UNITS``, the raw form of what was read and its assembly into checked load cases.

Examples
--------
>>> from solver.errors import LtcaFormatError
>>> try:
...     loads_csv("# format: hypodyn-ltca 2\\n")
... except LtcaFormatError as err:
...     print(err.problems[0])
row 1, column format: unsupported format version 2; this reader supports hypodyn-ltca 1
"""

from __future__ import annotations

from solver.design import Design
from solver.ltca._reading import SI_UNITS, UNITS
from solver.ltca.csv_format import dumps_csv, loads_csv
from solver.ltca.data import LtcaData
from solver.ltca.json_format import dumps_json, loads_json
from solver.ltca.validation import (
    FORCE_RTOL,
    NORMAL_TOLERANCE,
    POSITION_RANGE_FACTOR,
    ROLL_GRID_RTOL,
    TORQUE_RTOL,
    validate,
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
