"""hypodyn solver: LTCA data, mesh synthesis, the 14-DOF hypoid model and its analyses.

A pure numerical library: no file, network or database access. SI units throughout.

Package map:

* ``design``: the gear-system design, typed and validated (frozen pydantic models), and
  :func:`parse_design`;
* ``reference``: the reference design, an automotive-class 11×41 hypoid pair;
* ``ltca/``: LTCA contact cells per load case and roll angle: the in-memory data, the neutral
  file format ``hypodyn-ltca`` (CSV and JSON) and the built-in LTCA from blank geometry and
  ease-off;
* ``synthesis``: mesh synthesis, LTCA contact cells → single- and multi-point mesh parameters;
* ``mesh_params``: mesh-parameter tables per roll angle (time-varying) and their time averages;
* ``mesh_source``: the one rule that turns a mesh source (constant, built-in LTCA, LTCA data)
  and a torque into a run's mesh (:func:`~solver.mesh_source.resolve_mesh`);
* ``interpolation``: smooth interpolation of a mesh table in pinion roll angle;
* ``model``: the 14-DOF coupled hypoid model: mass, stiffness, damping and gyroscopic matrices,
  static equilibrium;
* ``linear``: linear time-invariant analyses: modes, Campbell diagram, frequency response to
  transmission-error excitation, single- vs multi-point comparison;
* ``nltv/``: nonlinear time-varying dynamics of the 14-DOF model (time-varying multi-point mesh
  with backlash, steady states, sweeps, per-tooth force histories);
* ``durability/``: durability from per-tooth dynamic force histories: cycles, stress, S-N,
  damage, K_v, wear;
* ``geometry``: body frames, directional vectors and rotation radii;
* ``errors``: the exceptions (:class:`SolverInputError`, :class:`LtcaFormatError`) and
  :class:`~solver.errors.Problem`;
* ``readonly``: read-only array copies for frozen inputs and results;
* ``vocabulary``: the closed sets of names (flanks, members, mesh models, sweep directions,
  point statuses, regimes, …) as ``Literal`` types with their value tuples.

This package re-exports only the entry points below, and imports the ones that need pydantic on
first access, so ``import solver`` (and ``import solver.vocabulary``) stays cheap; the numerical
modules are imported where used (some need scipy or numba).

Examples
--------
>>> from solver import reference_design
>>> reference_design().teeth.pinion
11
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from solver.errors import LtcaFormatError, SolverInputError

if TYPE_CHECKING:
    from solver.design import Design, parse_design
    from solver.reference import reference_design

__all__ = [
    "Design",
    "LtcaFormatError",
    "SolverInputError",
    "parse_design",
    "reference_design",
]

#: Re-exported names imported on first access (PEP 562), by module.
_LAZY = {"Design": "solver.design", "parse_design": "solver.design",
         "reference_design": "solver.reference"}


def __getattr__(name: str) -> object:
    """The lazily re-exported names (see ``_LAZY``)."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
