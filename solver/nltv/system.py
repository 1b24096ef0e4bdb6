"""The NLTV system: matrices, mesh tables, loads and the static starting state.

Built once per (design, mesh, torque) and shared by every point of a sweep. Frequency enters
only through the pinion speed Ω_p = 2π f_m / N_p (gyroscopic matrix Ω_p G₁, TE rate Ω_p e'(φ))
and the time step dt = 1 / (f_m n_steps).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.errors import SolverInputError
from solver.mesh_params import MeanMesh, MeshTable
from solver.model import (
    HypoidModel,
    build_model,
    external_load,
    static_equilibrium,
)
from solver.nltv.tables import MeshTimeTables, tables_from_mean, tables_from_mesh
from solver.vocabulary import SteadyStatus

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: Coast-side (back) contact reuses the drive-side stiffness, directional vectors and TE:
#: the only coast model available without coast-flank LTCA data (docs/formulation.md §8.4).
COAST_MODEL = "mirrored drive-side parameters"

#: Classical RK4 is stable for |λ dt| < 2.83 on the imaginary axis; we stay below 2.8.
RK4_STABILITY_LIMIT = 2.8


@dataclass(frozen=True)
class NltvOptions:
    """Numerical settings of the NLTV solution.

    Attributes
    ----------
    min_steps_per_cycle : int
        Fewest RK4 steps per mesh cycle (docs/formulation.md §5.1 asks for ≥ 128; 288 keeps the
        RMS mesh force within 0.1 % of the halved step on the reference multi-point mesh, where
        pair entry and exit make the force jump).
    max_phase_per_step : float, rad
        Upper bound on ω_max dt, with ω_max the highest natural frequency of the mean model;
        the step count per cycle is the smallest multiple of the system's ``step_multiple``
        (2 n_roll for a synthesized table, so pair entry and exit fall on step boundaries)
        meeting both limits (:meth:`NltvSystem.steps_per_cycle`).
    steps_per_cycle : int or None
        Force a step count; ``None`` chooses as above.
    tolerance : float
        Poincaré convergence: ‖y(t + nT) − y(t)‖_E < tolerance · ‖y_static‖_E, in the energy
        norm ‖y‖_E² = qᵀ K̄ q + q̇ᵀ M q̇ (blind to the rigid drivetrain rotation).
    converged_cycles : int
        Consecutive cycles the test must pass.
    max_cycles : int
        Cap on integrated cycles per point; reaching it gives status ``"max_cycles"``.
    max_period : int
        Longest period (in mesh cycles) looked for.
    record_cycles : int
        Steady-state cycles recorded (rounded up to a multiple of the period).
    warmup_cycles : int
        Cycles integrated before the first shooting step.
    shooting : bool
        Newton iterations on the Poincaré map (finite-difference monodromy) to reach the
        periodic orbit in a few cycles, instead of waiting for the lightly damped driveline
        modes to decay; the orbit is then verified by plain integration.
    newton_iterations : int
    gate_damping : bool
        Mesh damping only in contact (docs/formulation.md §3.3); ``False`` keeps it in the gap too.
    """

    min_steps_per_cycle: int = 288
    max_phase_per_step: float = 0.25
    steps_per_cycle: int | None = None
    tolerance: float = 1e-6
    converged_cycles: int = 5
    max_cycles: int = 3000
    max_period: int = 4
    record_cycles: int = 32
    warmup_cycles: int = 4
    shooting: bool = True
    newton_iterations: int = 16
    gate_damping: bool = True

    def __post_init__(self) -> None:
        for name in (
            "min_steps_per_cycle",
            "converged_cycles",
            "max_cycles",
            "max_period",
            "record_cycles",
            "warmup_cycles",
            "newton_iterations",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise SolverInputError(f"NltvOptions.{name} must be an integer, not {value!r}")
        if self.steps_per_cycle is not None and (
            isinstance(self.steps_per_cycle, bool) or not isinstance(self.steps_per_cycle, int)
        ):
            raise SolverInputError(
                f"NltvOptions.steps_per_cycle must be an integer, not {self.steps_per_cycle!r}"
            )
        checks = [
            ("min_steps_per_cycle", self.min_steps_per_cycle >= 8),
            ("max_phase_per_step", 0 < self.max_phase_per_step <= 2.0),
            ("steps_per_cycle", self.steps_per_cycle is None or self.steps_per_cycle >= 8),
            ("tolerance", 0 < self.tolerance < 1),
            ("converged_cycles", self.converged_cycles >= 1),
            ("max_cycles", self.max_cycles >= 10),
            ("max_period", 1 <= self.max_period <= 16),
            ("record_cycles", self.record_cycles >= 1),
            ("warmup_cycles", self.warmup_cycles >= 0),
            ("newton_iterations", self.newton_iterations >= 0),
        ]
        for name, ok in checks:
            if not ok:
                raise SolverInputError(
                    f"NltvOptions.{name} is out of range: {getattr(self, name)!r}"
                )


@dataclass(frozen=True, eq=False)
class NltvSystem:
    """Everything the integrator needs, for one design, mesh and torque.

    Attributes
    ----------
    model : HypoidModel
        The mean-parameter model (matrices, static solution, LTI comparisons).
    kind : {"single", "multi"}
    minv : shape (14,) — diagonal of M⁻¹
    stiffness : shape (14, 14) — K_structure (the mesh is in the tables)
    damping : shape (14, 14) — C_structure (element model) or the modal C
    gyroscopic_unit : shape (14, 14) — G₁, with G(Ω_p) = Ω_p G₁
    load : shape (14,) — Q_ext = [0…; T_e; −T_L] with T_L from the static mean-torque balance
    backlash : float, m — total backlash B along each line of action
    static_state : shape (28,) — [q_s; 0]
    energy_matrix : shape (14, 14) — K̄ = K_structure + K̄_mesh, for the Poincaré norm
    h_reference : shape (14,) — stiffness-weighted mean h̃, for the translational DTE
    omega_max : float, rad/s — highest undamped natural frequency of the mean model
    teeth_pinion, teeth_gear : int
    coast_model : str
    """

    model: HypoidModel
    kind: str
    minv: FloatArray
    stiffness: FloatArray
    damping: FloatArray
    gyroscopic_unit: FloatArray
    load: FloatArray
    backlash: float
    static_state: FloatArray
    energy_matrix: FloatArray
    h_reference: FloatArray
    omega_max: float
    teeth_pinion: int
    teeth_gear: int
    coast_model: str
    _make_tables: Callable[[int], MeshTimeTables] = field(repr=False)
    step_multiple: int = 1
    _cache: dict[int, MeshTimeTables] = field(default_factory=dict, repr=False)

    def tables(self, n_steps: int) -> MeshTimeTables:
        """Mesh tables with 2 n_steps rows per cycle (RK4 step starts and midpoints)."""
        if n_steps not in self._cache:
            self._cache[n_steps] = self._make_tables(2 * n_steps)
        return self._cache[n_steps]

    def pinion_speed(self, mesh_frequency_hz: float) -> float:
        """Ω_p = 2π f_m / N_p, rad/s."""
        return 2.0 * np.pi * mesh_frequency_hz / self.teeth_pinion

    def steps_per_cycle(self, mesh_frequency_hz: float, options: NltvOptions) -> int:
        """RK4 steps per mesh cycle at ``mesh_frequency_hz``: the smallest multiple of
        ``step_multiple`` that is ≥ the minimum and gives ω_max dt ≤ ``max_phase_per_step``.

        For a synthesized table ``step_multiple`` is 2 n_roll, so every tooth pair's contact
        window edge (half a roll step beyond its sampled contact, where its stiffness jumps)
        falls on a step boundary: a jump inside an RK4 step would cut the method to first
        order (halving dt changed the RMS force by 0.5 % with power-of-two step counts)."""
        if options.steps_per_cycle is not None:
            phase = self.omega_max / (mesh_frequency_hz * options.steps_per_cycle)
            if phase > RK4_STABILITY_LIMIT:
                raise SolverInputError(
                    f"NltvOptions.steps_per_cycle={options.steps_per_cycle} is unstable at "
                    f"{mesh_frequency_hz:g} Hz: ω_max dt = {phase:.2f} > {RK4_STABILITY_LIMIT} "
                    f"(need ≥ {int(np.ceil(self.omega_max / (mesh_frequency_hz * 2.5)))} steps)"
                )
            return options.steps_per_cycle
        need = self.omega_max / (mesh_frequency_hz * options.max_phase_per_step)
        n = max(options.min_steps_per_cycle, int(np.ceil(need)))
        m = self.step_multiple
        return int(m * int(np.ceil(n / m)))

    def energy_norm(self, y: FloatArray) -> FloatArray:
        """‖y‖_E over the last axis of ``y`` (shape (..., 28)), J^½."""
        q, v = y[..., :14], y[..., 14:]
        e = np.einsum("...i,ij,...j->...", q, self.energy_matrix, q) + np.einsum(
            "...i,i,...i->...", v, 1.0 / self.minv, v
        )
        return np.asarray(np.sqrt(np.maximum(e, 0.0)), dtype=np.float64)


def _gyroscopic_unit(model: HypoidModel) -> FloatArray:
    return np.asarray(model.gyroscopic(1.0), dtype=np.float64)


def build_nltv_system(
    design: Design,
    mesh: MeshTable | MeanMesh,
    *,
    te_amplitude: ComplexArray | None = None,
    harmonic: int = 1,
    pinion_torque: float | None = None,
    backlash: float | None = None,
) -> NltvSystem:
    """Assemble the NLTV system.

    Parameters
    ----------
    design : Design
    mesh : MeshTable or MeanMesh
        A synthesized table (time-varying parameters, its unloaded TE is the excitation), or
        mean parameters with ``te_amplitude`` (shape (n_if,), complex, m) as a harmonic TE of
        order ``harmonic`` on each interface.
    pinion_torque : float, N·m, optional
        Engine torque; default the table's synthesis torque (or the design's nominal torque).
    backlash : float, m, optional
        Total backlash B along the line of action; default ``design.backlash``.
    """
    if isinstance(mesh, MeshTable):
        mean = mesh.mean()
        torque = mesh.pinion_torque if pinion_torque is None else pinion_torque
    else:
        mean = mesh
        if te_amplitude is None:
            raise SolverInputError("te_amplitude is required with a MeanMesh")
        torque = design.operating.pinion_torque if pinion_torque is None else pinion_torque
    model = build_model(design, mean)
    static = static_equilibrium(model, torque)
    eta = float(np.sum(model.mesh_damping) / max(np.sum(model.mesh_stiffness), 1e-300))
    if isinstance(mesh, MeshTable):
        table = mesh

        def make(n_grid: int) -> MeshTimeTables:
            return tables_from_mesh(table, n_grid, eta, torque)
    else:
        amp = np.asarray(te_amplitude, dtype=np.complex128)
        if amp.shape != (mean.n_interfaces,):
            raise SolverInputError(f"te_amplitude must have shape ({mean.n_interfaces},)")

        def make(n_grid: int) -> MeshTimeTables:
            return tables_from_mean(
                mean,
                np.asarray(model.mesh_damping),
                design.teeth.pinion,
                n_grid,
                amp,
                harmonic,
                quasi_static_force=np.asarray(static.mesh_force),
            )

    b = design.backlash if backlash is None else float(backlash)
    if not b > 0:
        raise SolverInputError(f"backlash must be positive, not {b!r}")
    w = model.mesh_stiffness / model.mesh_stiffness.sum()
    eig = np.linalg.eigvals(np.linalg.solve(model.M, model.K))
    return NltvSystem(
        model=model,
        kind=mean.kind,
        minv=1.0 / np.diag(model.M),
        stiffness=np.array(model.K_structure),
        damping=np.array(model.C_structure),
        gyroscopic_unit=_gyroscopic_unit(model),
        load=external_load(static.pinion_torque, static.load_torque),
        backlash=b,
        static_state=np.concatenate([static.displacement, np.zeros(14)]),
        energy_matrix=np.array(model.K),
        h_reference=w @ model.h_tilde,
        omega_max=float(np.sqrt(np.max(np.abs(eig)))),
        step_multiple=2 * mesh.roll_angles.shape[0] if isinstance(mesh, MeshTable) else 1,
        teeth_pinion=design.teeth.pinion,
        teeth_gear=design.teeth.gear,
        coast_model=COAST_MODEL,
        _make_tables=make,
    )


#: How an NLTV point ended (the vocabulary's steady-state statuses).
StatusName = SteadyStatus
