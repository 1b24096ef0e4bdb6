"""Where a run's mesh comes from: one rule for the command line, the API and the workers.

A mesh source is the design's constant single-point mesh (``constant``), the built-in LTCA of
the design (``builtin``), or LTCA data from elsewhere (``ltca``, already parsed and validated
against the design). :func:`resolve_mesh` turns it into the mean mesh parameters (for the
linear model) and, when synthesized, the roll-angle table (for the NLTV model), at the run's
pinion torque.

The torque rule:

* the run's pinion torque is the one asked for, else the design's
  ``operating.pinion_torque``;
* the built-in LTCA is generated at that torque (and at 1.1 times it for the incremental
  stiffness, which differentiates between two load cases);
* LTCA data with one load case is synthesized at that load case's own torque, whatever the
  run's torque (the mesh was computed for one load; the dynamics run at the run's torque);
  data with several load cases must hold one at the run's torque.

Examples
--------
>>> from solver.reference import reference_design
>>> mesh = resolve_mesh(reference_design(), "constant")
>>> mesh.label, mesh.torque, mesh.table is None
('constant single-point (design mesh_constant)', 300.0, True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from solver.design import Design
from solver.errors import SolverInputError
from solver.ltca.builtin import generate_ltca
from solver.ltca.data import LtcaData
from solver.mesh_params import MeanMesh, MeshTable, constant_mesh
from solver.synthesis import SynthesisOptions, synthesize
from solver.vocabulary import MeshModel, MeshSourceKind

if TYPE_CHECKING:
    from solver.nltv.system import NltvSystem

#: Ratio of the second built-in load case to the first, for the incremental stiffness.
INCREMENTAL_TORQUE_STEP = 1.1


@dataclass(frozen=True, eq=False)
class ResolvedMesh:
    """The mesh of one design at one operating torque.

    Attributes
    ----------
    label : str
        What the mesh is, for tables and plots ("multi-point, built-in LTCA").
    mean : MeanMesh
        Time-averaged parameters, one entry per interface.
    table : MeshTable or None
        The synthesized roll-angle table; None for the constant mesh.
    torque : float, N·m
        The run's pinion torque (see the module docstring for the rule).
    """

    label: str
    mean: MeanMesh
    table: MeshTable | None
    torque: float


def run_torque(design: Design, torque: float | None) -> float:
    """The run's pinion torque, N·m: ``torque`` if given, else the design's nominal one."""
    return design.operating.pinion_torque if torque is None else float(torque)


def builtin_torques(torque: float, options: SynthesisOptions) -> list[float]:
    """Load cases the built-in LTCA must produce at run torque ``torque`` (N·m): the torque,
    and one :data:`INCREMENTAL_TORQUE_STEP` above it for the incremental stiffness."""
    if options.stiffness == "incremental":
        return [torque, INCREMENTAL_TORQUE_STEP * torque]
    return [torque]


def load_case_torque(case_torques: Sequence[float], torque: float) -> float:
    """The torque of the load case a run at ``torque`` (N·m) synthesizes, among LTCA data
    holding load cases at ``case_torques``: the only one, else the one at ``torque``."""
    return float(case_torques[0]) if len(case_torques) == 1 else torque


def resolve_mesh(
    design: Design,
    kind: MeshSourceKind,
    *,
    ltca: LtcaData | None = None,
    model: MeshModel = "multi",
    torque: float | None = None,
    options: SynthesisOptions | None = None,
    ltca_name: str = "LTCA data",
) -> ResolvedMesh:
    """The mesh parameters of ``design`` from the source ``kind`` at the run torque.

    Parameters
    ----------
    design : Design
    kind : {"constant", "builtin", "ltca"}
    ltca : LtcaData, optional
        The data of kind ``"ltca"`` (validated against ``design``).
    model : {"single", "multi"}
        Mesh model of a synthesized mesh (ignored by ``"constant"``).
    torque : float, N·m, optional
        The run's pinion torque; default the design's ``operating.pinion_torque``.
    options : SynthesisOptions, optional
    ltca_name : str
        How the label names the LTCA data (a file name, a dataset id).

    Raises
    ------
    SolverInputError
        If the design has no ``mesh_constant`` block (kind ``"constant"``), no data is given
        (kind ``"ltca"``), or the data hold no load case at the run torque.
    """
    t = run_torque(design, torque)
    opts = options or SynthesisOptions()
    if kind == "constant":
        if design.mesh_constant is None:
            raise SolverInputError("mesh_constant: the design has no constant mesh block")
        return ResolvedMesh("constant single-point (design mesh_constant)",
                            constant_mesh(design), None, t)
    if kind == "builtin":
        torques = builtin_torques(t, opts)
        table = synthesize(generate_ltca(design, torques), design, model=model,
                           pinion_torque=torques[0], options=opts)
        return ResolvedMesh(f"{model}-point, built-in LTCA", table.mean(), table, t)
    if kind == "ltca":
        if ltca is None:
            raise SolverInputError("ltca: mesh source 'ltca' needs LTCA data")
        case = load_case_torque([lc.pinion_torque for lc in ltca.load_cases], t)
        table = synthesize(ltca, design, model=model, pinion_torque=case, options=opts)
        return ResolvedMesh(f"{model}-point from {ltca_name}", table.mean(), table, t)
    raise SolverInputError(f"mesh source must be 'constant', 'builtin' or 'ltca', not {kind!r}")


def nltv_system(design: Design, mesh: ResolvedMesh) -> NltvSystem:
    """The NLTV system of a resolved mesh at its run torque: the synthesized table (its
    unloaded TE is the excitation), or the constant mesh excited by the design's
    ``operating.transmission_error_amplitude``.

    (The NLTV package is imported here, not at the top, so that the linear analyses that
    resolve meshes do not load the compiled kernels.)
    """
    from solver.nltv.system import build_nltv_system

    if mesh.table is not None:
        return build_nltv_system(design, mesh.table, pinion_torque=mesh.torque)
    amplitude = np.array([design.operating.transmission_error_amplitude + 0j])
    return build_nltv_system(design, mesh.mean, te_amplitude=amplitude, pinion_torque=mesh.torque)
