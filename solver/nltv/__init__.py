"""Nonlinear time-varying (NLTV) dynamics of the 14-DOF hypoid model (docs/formulation.md §3.3–§5).

Package map, from the inner loop out:

* ``contact``: the mesh contact law F(x, ẋ) (shifted backlash, clipped, gated damping), once,
  as a compiled scalar function and its numpy twin, and the contact-state thresholds.
* ``kernel``: compiled fixed-step RK4 over mesh cycles (numba, ``nogil``); its per-frequency
  inputs are one :class:`KernelInputs`.
* ``tables``: mesh parameters tabulated on the roll grid of one mesh cycle, with the left
  limits at the step ends.
* ``system``: :class:`NltvSystem` (matrices, tables, loads, static state) and
  :class:`NltvOptions`.
* ``steady``: one operating point to steady state (shooting, Poincaré verification,
  recording): :func:`solve_point`, :class:`SteadyState`.
* ``sweep``: frequency sweeps, independent or by continuation, with jumps and hysteresis.
* ``outputs``: time histories and the per-point summary (DTE, forces, harmonics, regimes).
* ``history``: the force on one physical tooth pair over its whole engagement.
"""

from solver.nltv.contact import (
    BACK_CONTACT,
    DRIVE_CONTACT,
    NO_CONTACT,
    contact_force,
    contact_force_array,
    contact_state_array,
)
from solver.nltv.history import NO_SLOT, ToothForceHistory, all_tooth_histories, tooth_force_history
from solver.nltv.kernel import KernelInputs
from solver.nltv.outputs import (
    PointSummary,
    TimeHistories,
    mesh_harmonics,
    summarize,
    time_histories,
)
from solver.nltv.steady import SteadyState, kernel_inputs, solve_point
from solver.nltv.sweep import Direction, Jump, Mode, SweepResult, dte_rms, jumps_and_bands, sweep
from solver.nltv.system import COAST_MODEL, NltvOptions, NltvSystem, StatusName, build_nltv_system
from solver.nltv.tables import MeshTimeTables, StepEnds, tables_from_mean, tables_from_mesh
from solver.vocabulary import REGIMES, Regime

__all__ = [
    "BACK_CONTACT",
    "COAST_MODEL",
    "DRIVE_CONTACT",
    "NO_CONTACT",
    "NO_SLOT",
    "REGIMES",
    "Direction",
    "Jump",
    "KernelInputs",
    "MeshTimeTables",
    "Mode",
    "NltvOptions",
    "NltvSystem",
    "PointSummary",
    "Regime",
    "StatusName",
    "SteadyState",
    "StepEnds",
    "SweepResult",
    "TimeHistories",
    "ToothForceHistory",
    "all_tooth_histories",
    "build_nltv_system",
    "contact_force",
    "contact_force_array",
    "contact_state_array",
    "dte_rms",
    "jumps_and_bands",
    "kernel_inputs",
    "mesh_harmonics",
    "solve_point",
    "summarize",
    "sweep",
    "tables_from_mean",
    "tables_from_mesh",
    "time_histories",
    "tooth_force_history",
]
