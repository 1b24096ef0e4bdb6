"""Design-of-experiments methods: how a study's parameter space becomes its runs.

Each method is one entry of :data:`DOE_METHODS` with three operations on a parameter space
(:class:`~service.study_spec.SpaceSpec`): :meth:`~DoeMethod.validate` (the space's own rules,
as ``ValueError`` messages), :meth:`~DoeMethod.size` (runs it expands into) and
:meth:`~DoeMethod.sample` (the values, one row per run and one column per parameter, in the
order the parameters are given). A new method is one new subclass and one entry, plus its name
in :data:`SpaceKind`.

*Listed* methods take a list of values per parameter (``list``: zipped; ``grid``: Cartesian
product); *sampled* methods take ``{low, high}`` bounds, a sample count ``n`` and a seed
(``lhs``: Latin hypercube; ``sobol``: scrambled Sobol' sequence), via ``scipy.stats.qmc``.

Examples
--------
>>> from service.study_spec import SpaceSpec
>>> space = SpaceSpec.model_validate({"kind": "grid", "parameters": {
...     "backlash": [1e-4, 2e-4], "operating.pinion_torque": [100, 200, 300]}})
>>> DOE_METHODS["grid"].size(space), DOE_METHODS["grid"].sample(space)[1].tolist()
(6, [0.0001, 200.0])
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, ClassVar, Literal, get_args

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from service.study_spec import SpaceSpec

FloatArray = npt.NDArray[np.float64]

#: The names of the methods (the keys of :data:`DOE_METHODS`).
SpaceKind = Literal["list", "grid", "lhs", "sobol"]


class DoeMethod:
    """A way of expanding a parameter space into runs (subclass it; see the module)."""

    #: The method's name, the ``kind`` of a space.
    name: ClassVar[str]
    #: Whether it takes ``{low, high}`` bounds, ``n`` and ``seed`` (else lists of values).
    sampled: ClassVar[bool]
    #: One line for the API documentation.
    description: ClassVar[str]

    def validate(self, space: SpaceSpec) -> None:
        """Raise ``ValueError`` naming what the space gets wrong for this method."""

    def size(self, space: SpaceSpec) -> int:
        """Number of runs."""
        raise NotImplementedError

    def sample(self, space: SpaceSpec) -> FloatArray:
        """The parameter values, shape (size, number of parameters), SI units of each field."""
        raise NotImplementedError


def _lists(space: SpaceSpec) -> list[list[float]]:
    return [list(v) for v in space.parameters.values() if isinstance(v, list)]


def _bounds(space: SpaceSpec) -> tuple[FloatArray, FloatArray]:
    ranges = [v for v in space.parameters.values() if not isinstance(v, list)]
    return (np.array([r.low for r in ranges], dtype=np.float64),
            np.array([r.high for r in ranges], dtype=np.float64))


class _Listed(DoeMethod):
    sampled = False

    def validate(self, space: SpaceSpec) -> None:
        if space.n is not None:
            raise ValueError(f"n is only used with lhs and sobol, not {self.name!r}")
        if space.seed is not None:
            raise ValueError(f"seed is only used with lhs and sobol, not {self.name!r}")


class ListDoe(_Listed):
    name = "list"
    description = "equal-length lists of values, zipped: run i takes the i-th of each"

    def validate(self, space: SpaceSpec) -> None:
        super().validate(space)
        lengths = {p: len(v) for p, v in space.parameters.items() if isinstance(v, list)}
        if len(set(lengths.values())) > 1:
            raise ValueError("list needs equal-length lists, got "
                             + ", ".join(f"{p}: {k}" for p, k in lengths.items()))

    def size(self, space: SpaceSpec) -> int:
        lists = _lists(space)
        return len(lists[0]) if lists else 1

    def sample(self, space: SpaceSpec) -> FloatArray:
        return np.array(list(zip(*_lists(space), strict=True)), dtype=np.float64)


class GridDoe(_Listed):
    name = "grid"
    description = "lists of values, every combination (Cartesian product)"

    def size(self, space: SpaceSpec) -> int:
        return math.prod(len(v) for v in _lists(space))

    def sample(self, space: SpaceSpec) -> FloatArray:
        return np.array(list(itertools.product(*_lists(space))), dtype=np.float64)


class _Sampled(DoeMethod):
    sampled = True

    def validate(self, space: SpaceSpec) -> None:
        if space.n is None:
            raise ValueError(f"n is required with kind {self.name!r}")
        if not space.parameters:
            raise ValueError(f"kind {self.name!r} needs at least one parameter")

    def size(self, space: SpaceSpec) -> int:
        return int(space.n or 0)

    def sample(self, space: SpaceSpec) -> FloatArray:
        from scipy.stats import qmc

        low, high = _bounds(space)
        unit = self.unit_sample(len(low), int(space.n or 0), space.seed)
        out: FloatArray = qmc.scale(unit, low, high)
        return out

    def unit_sample(self, d: int, n: int, seed: int | None) -> FloatArray:
        """``n`` points of the unit hypercube of dimension ``d``, shape (n, d)."""
        raise NotImplementedError


class LatinHypercubeDoe(_Sampled):
    name = "lhs"
    description = "Latin hypercube sample of n points within {low, high} bounds"

    def unit_sample(self, d: int, n: int, seed: int | None) -> FloatArray:
        from scipy.stats import qmc

        out: FloatArray = qmc.LatinHypercube(d=d, rng=seed).random(n)
        return out


class SobolDoe(_Sampled):
    name = "sobol"
    description = "scrambled Sobol' sequence of n points (a power of two) within bounds"

    def validate(self, space: SpaceSpec) -> None:
        super().validate(space)
        n = int(space.n or 0)
        if n & (n - 1):
            lo = 1 << (n.bit_length() - 1)
            raise ValueError(f"sobol needs n a power of two (got {n}; use {lo} or {2 * lo})")

    def unit_sample(self, d: int, n: int, seed: int | None) -> FloatArray:
        from scipy.stats import qmc

        out: FloatArray = qmc.Sobol(d=d, scramble=True, rng=seed).random_base2(
            n.bit_length() - 1)
        return out


#: Every method by name.
DOE_METHODS: dict[str, DoeMethod] = {
    m.name: m for m in (ListDoe(), GridDoe(), LatinHypercubeDoe(), SobolDoe())}
if set(DOE_METHODS) != set(get_args(SpaceKind)):  # pragma: no cover - a programming error
    raise RuntimeError("SpaceKind must name exactly the methods of DOE_METHODS")
