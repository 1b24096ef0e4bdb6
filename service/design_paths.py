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
from dataclasses import dataclass
from typing import Any, Literal, Union

from pydantic import BaseModel, ValidationError
from pydantic_core import ErrorDetails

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


@dataclass(frozen=True)
class _Leaf:
    """A value to set, and the parameter path that sets it."""

    value: ParameterValue
    path: str


#: The parameters as a tree: field name or index → a subtree, or the leaf value to set.
_Tree = dict[str | int, "_Tree | _Leaf"]


def _tree(parameters: Mapping[str, ParameterValue]) -> _Tree:
    root: _Tree = {}
    for path, value in parameters.items():
        parts = tokens(path)
        node = root
        for token in parts[:-1]:
            child = node.setdefault(token, {})
            assert isinstance(child, dict)  # field_kind admits only leaves that are numbers
            node = child
        node[parts[-1]] = _Leaf(value, path)
    return root


def _first_path(tree: _Tree) -> str:
    """The first parameter path under ``tree`` (the one an error of the subtree names)."""
    sub = next(iter(tree.values()))
    return sub.path if isinstance(sub, _Leaf) else _first_path(sub)


class _Invalid(Exception):
    """Models along the paths rejected their new content: where each sits, and its error."""

    def __init__(self, failures: list[tuple[Sequence[str | int], list[ErrorDetails]]]) -> None:
        self.failures = failures

    def lines(self) -> list[str]:
        """``field.path: reason`` per problem, paths from the design's root (as
        :func:`~solver.design.format_validation_error` writes them for a whole design)."""
        out = []
        for where, errors in self.failures:
            for e in errors:
                loc = [str(p) for p in (*where, *e["loc"]) if not str(p).startswith("tuple[")]
                out.append(f"{'.'.join(loc) or '(root)'}: {e['msg']}")
        return out


def _rebuilt(node: Any, tree: _Tree, where: list[str | int]) -> Any:
    """``node`` (at ``where`` in the design) with every value of ``tree`` set: each changed
    model is validated once, after all its changed descendants, so a rule across fields sees
    every new value of a run together. Raises :class:`_Invalid` with every model that rejects
    its content (siblings included), :class:`FieldPathError` for a path the design cannot
    take."""
    failures: list[tuple[Sequence[str | int], list[ErrorDetails]]] = []
    if isinstance(node, tuple):
        items = list(node)
        for index, sub in tree.items():
            if not isinstance(index, int) or index >= len(items):
                path = sub.path if isinstance(sub, _Leaf) else _first_path(sub)
                raise FieldPathError(path, f"the design's {join(where)!r} has {len(items)} "
                                           f"entries, index {index} is out of range")
            try:
                items[index] = (sub.value if isinstance(sub, _Leaf)
                                else _rebuilt(items[index], sub, [*where, index]))
            except _Invalid as bad:
                failures += bad.failures
        if failures:
            raise _Invalid(failures)
        return tuple(items)
    updates: dict[str, Any] = {}
    for token, sub in tree.items():
        path = sub.path if isinstance(sub, _Leaf) else _first_path(sub)
        if not isinstance(node, BaseModel) or not isinstance(token, str):
            here = path if isinstance(sub, _Leaf) else join([*where, token])
            raise FieldPathError(path, f"the design has no {here!r} block to vary")
        if isinstance(sub, _Leaf):
            updates[token] = sub.value
            continue
        child = getattr(node, token)
        if child is None:
            raise FieldPathError(path, f"the design has no {join([*where, token])!r} block "
                                       "to vary")
        try:
            updates[token] = _rebuilt(child, sub, [*where, token])
        except _Invalid as bad:
            failures += bad.failures
    try:
        # with a child rejected, its old value stands in, so that the other new values of
        # this model are still checked (and only their own field errors are reported)
        rebuilt = type(node).model_validate({**node.__dict__, **updates})
    except ValidationError as err:
        if not failures:
            raise _Invalid([(where, err.errors())]) from None
        leaves = {t for t, sub in tree.items() if isinstance(sub, _Leaf)}
        own = [e for e in err.errors() if e["loc"] and e["loc"][0] in leaves]
        if own:
            failures.append((where, own))
        raise _Invalid(failures) from None
    if failures:
        raise _Invalid(failures)
    return rebuilt


def with_parameters(design: Design, parameters: Mapping[str, ParameterValue]) -> Design:
    """The variant of ``design`` with ``parameters`` (field path → value) set, validated as a
    whole: a rule across fields (``teeth.gear ≥ teeth.pinion``, an orthonormal frame, a
    symmetric support matrix) sees all of the run's values at once, whatever their order.

    Raises
    ------
    FieldPathError
        If a path crosses an absent optional block or a vector is shorter than the index.
    SolverInputError
        If the variant is not a valid design; the message lists every invalid field as
        ``path: reason`` (``(root)`` for a rule across fields), like :func:`parse_design`.
    """
    if not parameters:
        return design
    try:
        variant: Design = _rebuilt(design, _tree(parameters), [])
    except _Invalid as bad:
        raise SolverInputError("invalid design:\n" + "\n".join(bad.lines())) from None
    return variant
