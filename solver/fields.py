"""The constrained field types of every input schema: strict numbers and clean, bounded text.

One home for the rules (``docs/input-validation.md``), used by the design (:mod:`solver.design`),
the LTCA readers (:mod:`solver.ltca`) and the service's request schemas and query parameters:

* :data:`Number` is a finite float that refuses booleans and strings (``"mass": true`` is not
  1 kg); :data:`Integer` an integer that refuses booleans.
* :data:`Name`, :data:`Version` and :data:`Note` are strings of at most :data:`NAME_MAX`,
  :data:`VERSION_MAX` and :data:`NOTE_MAX` characters without NUL or other control characters
  (tab, line feed and carriage return are allowed in multi-line free text only);
  the limits match the database columns the text is stored in (``service/db/models.py``).

Examples
--------
>>> text_problem("gear\\x00", NAME_MAX)
'contains the control character U+0000 at position 4; control characters are not allowed'
>>> text_problem("x" * 201, NAME_MAX)
'is 201 characters long, more than the limit of 200'
>>> text_problem("line 1\\nline 2", NOTE_MAX, multiline=True) is None
True
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Annotated, Any

from pydantic import AfterValidator, AllowInfNan, BeforeValidator, Field, Strict
from pydantic_core import PydanticCustomError

#: Names, labels and tools: the String(200) columns (design, study, project, source_tool, ...).
NAME_MAX = 200
#: Versions: the String(100) column ``ltca_datasets.source_version``.
VERSION_MAX = 100
#: Free text (notes): stored as Text, bounded here so that one field cannot take megabytes.
NOTE_MAX = 10_000
#: Query-string words (sweep directions, ...): the String(16) columns.
WORD_MAX = 16

#: C0 and C1 control characters and DEL; tab, line feed and carriage return are told apart.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
_LINE_CONTROLS = frozenset("\t\n\r")


def text_problem(value: str, max_length: int, multiline: bool = False) -> str | None:
    """Why ``value`` is not acceptable text (None if it is): too long, or a control character
    (tab, LF and CR pass where ``multiline``)."""
    if len(value) > max_length:
        return f"is {len(value)} characters long, more than the limit of {max_length}"
    for match in _CONTROL.finditer(value):
        char = match.group()
        if not (multiline and char in _LINE_CONTROLS):
            allowed = " other than tab and line breaks" if multiline else ""
            return (f"contains the control character U+{ord(char):04X} at position "
                    f"{match.start()}; control characters{allowed} are not allowed")
    return None


def checked(max_length: int, multiline: bool = False) -> Callable[[str], str]:
    """A pydantic after-validator enforcing :func:`text_problem` (error type ``text_invalid``)."""

    def check(value: str) -> str:
        problem = text_problem(value, max_length, multiline)
        if problem is not None:
            raise PydanticCustomError("text_invalid", "text {problem}", {"problem": problem})
        return value

    return check


def _no_bool(kind: str, what: str) -> Callable[[Any], Any]:
    def check(value: Any) -> Any:
        if isinstance(value, bool):
            raise PydanticCustomError(kind, f"Input should be a valid {what}, not a boolean")
        return value

    return check


#: A finite float; integers are accepted, booleans, strings, NaN and ±inf are not.
Number = Annotated[float, BeforeValidator(_no_bool("float_type", "number")), Strict(),
                   AllowInfNan(False)]
#: An integer (booleans are not).
Integer = Annotated[int, BeforeValidator(_no_bool("int_type", "integer"))]
#: A one-line name or label (≤ NAME_MAX characters), e.g. a design's or a study's name.
Name = Annotated[str, Field(max_length=NAME_MAX), AfterValidator(checked(NAME_MAX))]
#: A one-line version string (≤ VERSION_MAX characters).
Version = Annotated[str, Field(max_length=VERSION_MAX), AfterValidator(checked(VERSION_MAX))]
#: Multi-line free text (≤ NOTE_MAX characters): notes.
Note = Annotated[str, Field(max_length=NOTE_MAX), AfterValidator(checked(NOTE_MAX, True))]
