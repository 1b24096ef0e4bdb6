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
The *sensitivity* methods are sampled too, with SALib, in the row order SALib's analysis needs
(run index i = sample row i): ``saltelli`` (Saltelli's extension of a Sobol' sequence of ``n``
base samples, ``n (2d + 2)`` runs with ``second_order``, else ``n (d + 2)``, for Sobol'
indices) and ``morris`` (``trajectories`` one-at-a-time trajectories on a ``levels``-level
grid, ``(d + 1)`` runs each, for elementary effects); :mod:`service.sensitivity` analyses them.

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
from typing import TYPE_CHECKING, Any, ClassVar, Literal, get_args

import numpy as np
import numpy.typing as npt

from service.design_paths import field_kind

if TYPE_CHECKING:
    from service.study_spec import SpaceSpec

FloatArray = npt.NDArray[np.float64]

#: The names of the methods (the keys of :data:`DOE_METHODS`).
SpaceKind = Literal["list", "grid", "lhs", "sobol", "saltelli", "morris"]


class DoeMethod:
    """A way of expanding a parameter space into runs (subclass it; see the module)."""

    #: The method's name, the ``kind`` of a space.
    name: ClassVar[str]
    #: Whether it takes ``{low, high}`` bounds, ``n`` and ``seed`` (else lists of values).
    sampled: ClassVar[bool]
    #: One line for the API documentation.
    description: ClassVar[str]
    #: The optional space fields (of :data:`METHOD_FIELDS`) this method reads.
    fields: ClassVar[frozenset[str]] = frozenset()

    def validate(self, space: SpaceSpec) -> None:
        """Raise ``ValueError`` naming what the space gets wrong for this method."""
        for field in METHOD_FIELDS:
            if getattr(space, field) is not None and field not in self.fields:
                users = [m.name for m in DOE_METHODS.values() if field in m.fields]
                raise ValueError(f"{field} is only used with {_and(users)}, not {self.name!r}")

    def check_field(self, field: str, value: int | bool, given: dict[str, Any]) -> None:
        """Raise ``ValueError`` (reported at ``space.<field>``) for a bad value of one of the
        method's fields; ``given`` holds the space fields validated before it."""

    def size(self, space: SpaceSpec) -> int:
        """Number of runs."""
        raise NotImplementedError

    def sample(self, space: SpaceSpec) -> FloatArray:
        """The parameter values, shape (size, number of parameters), SI units of each field."""
        raise NotImplementedError


#: The space fields only some methods read (each method lists its own in ``fields``).
METHOD_FIELDS = ("n", "seed", "second_order", "trajectories", "levels", "optimal_trajectories")


def _and(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _power_of_two(kind: str, n: int) -> None:
    if n & (n - 1):
        lo = 1 << (n.bit_length() - 1)
        raise ValueError(f"{kind} needs n a power of two (got {n}; use {lo} or {2 * lo})")


def _lists(space: SpaceSpec) -> list[list[float]]:
    return [list(v) for v in space.parameters.values() if isinstance(v, list)]


def _bounds(space: SpaceSpec) -> tuple[FloatArray, FloatArray]:
    ranges = [v for v in space.parameters.values() if not isinstance(v, list)]
    return (np.array([r.low for r in ranges], dtype=np.float64),
            np.array([r.high for r in ranges], dtype=np.float64))


class _Listed(DoeMethod):
    sampled = False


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
    fields = frozenset({"n", "seed"})

    def validate(self, space: SpaceSpec) -> None:
        super().validate(space)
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
        _power_of_two("sobol", int(space.n or 0))

    def unit_sample(self, d: int, n: int, seed: int | None) -> FloatArray:
        from scipy.stats import qmc

        out: FloatArray = qmc.Sobol(d=d, scramble=True, rng=seed).random_base2(
            n.bit_length() - 1)
        return out


def salib_problem(space: SpaceSpec) -> dict[str, Any]:
    """SALib's problem definition of a sampled space: names (the parameter paths, in order),
    ``num_vars`` and ``bounds`` ([low, high] per parameter, SI units)."""
    low, high = _bounds(space)
    return {"num_vars": len(low), "names": list(space.parameters),
            "bounds": [[float(lo), float(hi)] for lo, hi in zip(low, high, strict=True)]}


class SaltelliDoe(DoeMethod):
    """Saltelli's sampling scheme for Sobol' indices (``SALib.sample.sobol.sample``): ``n``
    base samples of a scrambled Sobol' sequence of dimension 2d (matrices A and B) and, per
    base sample, A, the d matrices A_B^i and, with ``second_order``, the d matrices B_A^i."""

    name = "saltelli"
    sampled = True
    fields = frozenset({"n", "seed", "second_order"})
    description = ("Saltelli sample for Sobol' indices: n base samples (a power of two), "
                   "n (2d + 2) runs with second_order (default), n (d + 2) without")

    def validate(self, space: SpaceSpec) -> None:
        super().validate(space)
        if space.n is None:
            raise ValueError("n is required with kind 'saltelli'")
        if not space.parameters:
            raise ValueError("kind 'saltelli' needs at least one parameter")

    def check_field(self, field: str, value: int | bool, given: dict[str, Any]) -> None:
        # SALib's Sobol' sequence keeps its balance properties (and the estimators their
        # convergence rate) only for a power of two; scipy warns otherwise
        if field == "n":
            _power_of_two("saltelli", int(value))

    def size(self, space: SpaceSpec) -> int:
        d = len(space.parameters)
        return int(space.n or 0) * ((2 * d + 2) if self.second_order(space) else (d + 2))

    @staticmethod
    def second_order(space: SpaceSpec) -> bool:
        """Whether the space samples second-order indices (the default)."""
        return space.second_order is not False

    def sample(self, space: SpaceSpec) -> FloatArray:
        from SALib.sample import sobol

        out: FloatArray = sobol.sample(salib_problem(space), int(space.n or 0),
                                       calc_second_order=self.second_order(space),
                                       scramble=True, seed=space.seed)
        return out


class MorrisDoe(DoeMethod):
    """Morris' elementary-effects design (``SALib.sample.morris.sample``): ``trajectories``
    one-at-a-time trajectories of d + 1 points on a ``levels``-level grid of the bounds,
    optionally the ``optimal_trajectories`` most spread of them (Campolongo et al. 2007)."""

    name = "morris"
    sampled = True
    fields = frozenset({"seed", "trajectories", "levels", "optimal_trajectories"})
    description = ("Morris elementary effects: trajectories of d + 1 runs on a levels-level "
                   "grid (default 4) within bounds")

    def validate(self, space: SpaceSpec) -> None:
        super().validate(space)
        if space.trajectories is None:
            raise ValueError("trajectories is required with kind 'morris'")
        if not space.parameters:
            raise ValueError("kind 'morris' needs at least one parameter")
        whole = [p for p in space.parameters if field_kind(p) == "int"]
        if whole:  # a rounded step may vanish, and SALib finds each step's parameter from X
            raise ValueError(f"morris needs real-valued fields; {whole[0]} is an integer field "
                             "(use saltelli, or a grid of whole numbers)")
        k = space.optimal_trajectories
        if k is not None and not 2 <= k <= space.trajectories:
            raise ValueError(f"optimal_trajectories ({k}) must be between 2 and trajectories "
                             f"({space.trajectories})")

    def check_field(self, field: str, value: int | bool, given: dict[str, Any]) -> None:
        if field == "levels" and (int(value) < 2 or int(value) % 2):
            raise ValueError(f"levels must be an even number of at least 2 (got {value}); "
                             "SALib's Morris design is biased for odd levels")
        if field == "trajectories" and int(value) < 2:
            raise ValueError(f"needs at least 2 trajectories (got {value})")

    def size(self, space: SpaceSpec) -> int:
        r = space.optimal_trajectories or space.trajectories or 0
        return int(r) * (len(space.parameters) + 1)

    def sample(self, space: SpaceSpec) -> FloatArray:
        from SALib.sample import morris

        out: FloatArray = morris.sample(salib_problem(space), int(space.trajectories or 0),
                                        num_levels=self.levels(space),
                                        optimal_trajectories=space.optimal_trajectories,
                                        seed=space.seed)
        return out

    @staticmethod
    def levels(space: SpaceSpec) -> int:
        """The grid levels p (SALib's default 4)."""
        return int(space.levels or 4)


#: Every method by name.
DOE_METHODS: dict[str, DoeMethod] = {
    m.name: m for m in (ListDoe(), GridDoe(), LatinHypercubeDoe(), SobolDoe(), SaltelliDoe(),
                        MorrisDoe())}
if set(DOE_METHODS) != set(get_args(SpaceKind)):  # pragma: no cover - a programming error
    raise RuntimeError("SpaceKind must name exactly the methods of DOE_METHODS")
