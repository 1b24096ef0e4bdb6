"""Design field paths: naming one number of a :class:`~solver.design.Design` and setting it.

A path walks the design model's fields and vector indices: ``"backlash"``,
``"operating.pinion_torque"``, ``"supports.pinion.stiffness[0]"``. :func:`field_kind` checks a
path against the model's types (so a study is rejected before anything runs), and
:func:`with_parameters` gives the design variant of a run: a new validated ``Design`` with the
values set, built from the parsed design directly (the models along each path are validated
again; the rest is shared, never re-parsed).

Examples
--------
>>> from solver.reference import reference_design
>>> field_kind("supports.pinion.stiffness[0]"), field_kind("teeth.pinion")
('float', 'int')
>>> with_parameters(reference_design(), {"backlash": 1.5e-4}).backlash
0.00015
"""

from __future__ import annotations

import re
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, Literal, Union

from pydantic import BaseModel, ValidationError

from solver.design import Design
from solver.errors import SolverInputError

#: A parameter value: a float field's float, an int field's int.
ParameterValue = float | int

_PATH = re.compile(r"^[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)*$")
_TOKEN = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")


class FieldPathError(ValueError):
    """A path the design cannot take a value at: ``path`` and the reason ``msg``."""

    def __init__(self, path: str, msg: str) -> None:
        self.path, self.msg = path, msg
        super().__init__(f"{path}: {msg}")


def tokens(path: str) -> list[str | int]:
    """The field names and indices of ``path``; ValueError if it is not a path."""
    if not _PATH.match(path):
        raise ValueError(f"{path!r} is not a field path (e.g. 'supports.pinion.stiffness[0]')")
    return [name if name else int(index) for name, index in _TOKEN.findall(path)]


def join(parts: Sequence[str | int]) -> str:
    """The path of ``parts`` (the inverse of :func:`tokens`)."""
    out = ""
    for t in parts:
        out += f"[{t}]" if isinstance(t, int) else (f".{t}" if out else t)
    return out


# --------------------------------------------------------------------------------------------
# Kinds: what a path names, from the model's types
# --------------------------------------------------------------------------------------------


def _strip(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _members(tp: Any) -> list[Any]:
    """The non-None alternatives of a union (or ``[tp]``)."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        return [_strip(a) for a in typing.get_args(tp) if a is not type(None)]
    return [tp]


def _leaf_kind(tp: Any, path: str, rest: Sequence[str | int]) -> Literal["float", "int"]:
    """Walk ``rest`` through the type ``tp``; the numeric kind of the leaf, or ValueError."""
    errors: list[str] = []
    for member in _members(_strip(tp)):
        try:
            return _walk(member, path, rest)
        except ValueError as exc:
            errors.append(str(exc))
    raise ValueError(errors[0])


def _walk(tp: Any, path: str, rest: Sequence[str | int]) -> Literal["float", "int"]:
    if not rest:
        if tp is float:
            return "float"
        if tp is int:
            return "int"
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            raise ValueError(f"{path!r} is a group of fields, not a number; name one of: "
                             + ", ".join(tp.model_fields))
        if typing.get_origin(tp) is tuple:
            raise ValueError(f"{path!r} is a vector, not a number; index it as {path}[i]")
        raise ValueError(f"{path!r} is not a numeric field")
    head, tail = rest[0], rest[1:]
    if isinstance(head, str):
        if not (isinstance(tp, type) and issubclass(tp, BaseModel)):
            raise ValueError(f"{path!r}: {head!r} follows a number or vector, which has no fields")
        if head not in tp.model_fields:
            raise ValueError(f"{path!r}: unknown field {head!r} (known: "
                             + ", ".join(tp.model_fields) + ")")
        return _leaf_kind(tp.model_fields[head].annotation, path, tail)
    if typing.get_origin(tp) is not tuple:
        raise ValueError(f"{path!r}: [{head}] indexes something that is not a vector")
    args = typing.get_args(tp)
    if len(args) == 2 and args[1] is Ellipsis:
        return _leaf_kind(args[0], path, tail)
    if head >= len(args):
        raise ValueError(f"{path!r}: index {head} is out of range (the vector has {len(args)})")
    return _leaf_kind(args[head], path, tail)


def field_kind(path: str) -> Literal["float", "int"]:
    """Whether the design field at ``path`` holds a float or an int; ValueError naming the
    unknown segment or why the field cannot be varied."""
    return _leaf_kind(Design, path, tokens(path))


# --------------------------------------------------------------------------------------------
# Variants: a design with values set
# --------------------------------------------------------------------------------------------


def _replaced(node: Any, parts: Sequence[str | int], value: Any, path: str, depth: int) -> Any:
    """``node`` with the value at ``parts`` replaced (models validated again on the way up;
    :class:`_Invalid` carries the first model that rejects its new content)."""
    token = parts[0]
    last = len(parts) == 1
    where = path if last else join(tokens(path)[: depth + 1])
    if isinstance(token, str):
        if not isinstance(node, BaseModel):
            raise FieldPathError(path, f"the design has no {where!r} block to vary")
        child = getattr(node, token)
        if child is None and not last:
            raise FieldPathError(path, f"the design has no {where!r} block to vary")
        new = value if last else _replaced(child, parts[1:], value, path, depth + 1)
        fields = {**node.__dict__, token: new}
        try:
            return type(node).model_validate(fields)
        except ValidationError as err:
            raise _Invalid(tokens(path)[:depth], err) from None
    if not isinstance(node, tuple) or token >= len(node):
        size = len(node) if isinstance(node, tuple) else 0
        raise FieldPathError(path, f"the design's {join(tokens(path)[:depth])!r} has {size} "
                                   f"entries, index {token} is out of range")
    item = value if last else _replaced(node[token], parts[1:], value, path, depth + 1)
    return (*node[:token], item, *node[token + 1:])


class _Invalid(Exception):
    """A model along a path rejected its new content: where it sits, and pydantic's error."""

    def __init__(self, where: Sequence[str | int], error: ValidationError) -> None:
        self.where, self.error = where, error

    def lines(self) -> list[str]:
        """``field.path: reason`` per problem, paths from the design's root (as
        :func:`~solver.design.format_validation_error` writes them for a whole design)."""
        out = []
        for e in self.error.errors():
            loc = [str(p) for p in (*self.where, *e["loc"]) if not str(p).startswith("tuple[")]
            out.append(f"{'.'.join(loc) or '(root)'}: {e['msg']}")
        return out


def with_parameters(design: Design, parameters: Mapping[str, ParameterValue]) -> Design:
    """The variant of ``design`` with ``parameters`` (field path → value) set.

    Raises
    ------
    FieldPathError
        If a path crosses an absent optional block or a vector is shorter than the index.
    SolverInputError
        If the variant is not a valid design; the message lists every invalid field as
        ``path: reason`` (``(root)`` for a rule across fields), like :func:`parse_design`.
    """
    variant: Design = design
    problems: list[str] = []
    for path, value in parameters.items():
        try:
            variant = _replaced(variant, tokens(path), value, path, 0)
        except _Invalid as bad:
            problems += bad.lines()
    if problems:
        raise SolverInputError("invalid design:\n" + "\n".join(problems))
    return variant
