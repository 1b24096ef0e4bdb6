"""Mesh parameters of every interface tabulated on a uniform roll grid over one mesh cycle.

The NLTV integrator steps in roll angle, so these tables are shared by every mesh frequency
that uses the same number of steps per cycle. Two builders: from a synthesized
:class:`~solver.mesh_params.MeshTable` (time-varying stiffness, unloaded TE, mesh point and line
of action per slot, with tooth-pair phasing), and from a :class:`~solver.mesh_params.MeanMesh`
with a harmonic TE (constant parameters: the LTI-consistency case).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.interpolation import slopes
from solver.mesh_params import MeanMesh, MeshTable

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


@dataclass(frozen=True, eq=False)
class StepEnds:
    """Interface parameters at the end of each RK4 step (left limits), n_steps rows.

    At a pair's contact-window edge on a step boundary the stiffness jumps: the last stage of
    the step ending there must see the value before the jump, the next step's first stage the
    value after it. Same fields and units as :class:`MeshTimeTables`.
    """

    stiffness: FloatArray
    damping: FloatArray
    te: FloatArray
    te_slope: FloatArray
    h: FloatArray
    line_of_action: FloatArray


@dataclass(frozen=True, eq=False)
class MeshTimeTables:
    """Interface parameters at ``n_grid`` roll angles φ_i = φ_0 + i Δφ / n_grid.

    Attributes
    ----------
    roll_angles : shape (n_grid,), rad
    pairs : shape (n_if,), int — slot labels (see :func:`solver.mesh_params.physical_pairs`)
    mesh_pitch : float, rad — Δφ = 2π / N_p
    stiffness : shape (n_grid, n_if), N/m — k_j(φ), 0 outside the contact window
    damping : shape (n_grid, n_if), N·s/m — c_j(φ)
    te : shape (n_grid, n_if), m — e_j(φ), the TE subtracted from the approach
    te_slope : shape (n_grid, n_if), m/rad — de_j/dφ
    stiffness_slope : shape (n_grid, n_if), N/m/rad — dk_j/dφ (for the energy balance)
    h : shape (n_grid, n_if, 14) — h̃_j(φ) = [h_p; −h_g; 0; 0]
    line_of_action : shape (n_grid, n_if, 3) — L_j(φ), global frame
    quasi_static_force : shape (n_grid, n_if), N — the LTCA force share at φ (0 if none)
    end : StepEnds or None
        Left limits at every step end (rows 2, 4, …, n_grid, the last at the cycle end) for
        the last RK4 stage; None when the parameters are continuous (then the next step's
        start row is the limit).
    """

    roll_angles: FloatArray
    pairs: npt.NDArray[np.int64]
    mesh_pitch: float
    stiffness: FloatArray
    damping: FloatArray
    te: FloatArray
    te_slope: FloatArray
    stiffness_slope: FloatArray
    h: FloatArray
    line_of_action: FloatArray
    quasi_static_force: FloatArray
    end: StepEnds | None = None

    def step_ends(self) -> StepEnds:
        """Left limits at the step ends: ``end``, or the following start rows."""
        if self.end is not None:
            return self.end
        nxt = np.roll(np.arange(self.n_grid), -2)[::2]
        return StepEnds(self.stiffness[nxt], self.damping[nxt], self.te[nxt],
                        self.te_slope[nxt], self.h[nxt], self.line_of_action[nxt])

    def __post_init__(self) -> None:
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    @property
    def n_grid(self) -> int:
        return int(self.roll_angles.shape[0])

    @property
    def n_interfaces(self) -> int:
        return int(self.pairs.shape[0])


def _h_tilde(h_pinion: FloatArray, h_gear: FloatArray) -> FloatArray:
    shape = h_pinion.shape[:-1]
    h = np.zeros((*shape, 14))
    h[..., :6] = h_pinion
    h[..., 6:12] = -h_gear
    return h


def _grid(phi0: float, pitch: float, n_grid: int) -> FloatArray:
    return np.asarray(phi0 + np.arange(n_grid) * pitch / n_grid, dtype=np.float64)


def tables_from_mesh(
    table: MeshTable, n_grid: int, damping_per_stiffness: float, pinion_torque: float | None = None
) -> MeshTimeTables:
    """Tabulate a synthesized mesh; the unloaded TE e_0 is the TE excitation.

    Parameters
    ----------
    table : MeshTable
    n_grid : int
        Roll angles per mesh cycle.
    damping_per_stiffness : float, s
        c_j(φ) = η k_j(φ): the mesh damper follows the stiffness of each pair (η = c̄/k̄ of
        the whole mesh, see :func:`solver.model.build_model`).
    pinion_torque : float, N·m, optional
        Torque of the dynamic run. The quasi-static shares are the LTCA's at the synthesis
        torque scaled by pinion_torque / table.pinion_torque (the stiffness, TE and contact
        window stay those of the synthesis torque: synthesize at the run's torque to avoid it).
    """
    torque_scale = 1.0 if pinion_torque is None else pinion_torque / table.pinion_torque
    phi = _grid(float(table.roll_angles[0]), table.mesh_pitch, n_grid)
    state = table.evaluate(phi)
    dk, de = slopes(table, phi)
    phi_end = phi[::2] + 2.0 * table.mesh_pitch / n_grid          # end of each RK4 step
    left = table.evaluate(phi_end, side="left")
    _, de_left = slopes(table, phi_end, side="left")
    ends = StepEnds(left.stiffness, damping_per_stiffness * left.stiffness, left.te_unloaded,
                    de_left, _h_tilde(left.h_pinion, left.h_gear), left.line_of_action)
    return MeshTimeTables(
        roll_angles=phi,
        pairs=np.array(table.pairs),
        mesh_pitch=table.mesh_pitch,
        stiffness=state.stiffness,
        damping=damping_per_stiffness * state.stiffness,
        te=state.te_unloaded,
        te_slope=de,
        stiffness_slope=dk,
        h=_h_tilde(state.h_pinion, state.h_gear),
        line_of_action=state.line_of_action,
        quasi_static_force=torque_scale * np.where(state.in_contact, state.force, 0.0),
        end=ends,
    )


def tables_from_mean(
    mean: MeanMesh,
    mesh_damping: FloatArray,
    teeth_pinion: int,
    n_grid: int,
    te_amplitude: ComplexArray,
    harmonic: int = 1,
    phi0: float = 0.0,
    quasi_static_force: FloatArray | None = None,
) -> MeshTimeTables:
    """Constant mean parameters with a harmonic TE on each interface.

    ``quasi_static_force`` (shape (n_if,), N) is each interface's static force at the run's
    torque (default the mean mesh's own force).

    e_j(φ) = ē_0,j + Re{Ê_j exp(i n N_p (φ − φ_0))}, with Ê_j = ``te_amplitude[j]`` (m) and
    n = ``harmonic``; so e_j(t) = ē_0,j + Re{Ê_j e^{i n ω_m t}} at φ = φ_0 + Ω_p t, the
    excitation of :func:`solver.linear.frequency_response`.
    """
    pitch = 2.0 * np.pi / teeth_pinion
    phi = _grid(phi0, pitch, n_grid)
    n_if = mean.n_interfaces
    arg = harmonic * teeth_pinion * (phi - phi0)
    amp = np.asarray(te_amplitude, dtype=np.complex128).reshape(1, n_if)
    rot = np.exp(1j * arg)[:, None]
    ones = np.ones((n_grid, 1))
    return MeshTimeTables(
        roll_angles=phi,
        pairs=np.array(mean.pairs),
        mesh_pitch=pitch,
        stiffness=ones * mean.stiffness[None, :],
        damping=ones * mesh_damping[None, :],
        te=mean.te_unloaded[None, :] + np.real(amp * rot),
        te_slope=np.real(1j * harmonic * teeth_pinion * amp * rot),
        stiffness_slope=np.zeros((n_grid, n_if)),
        h=np.broadcast_to(_h_tilde(mean.h_pinion, mean.h_gear), (n_grid, n_if, 14)).copy(),
        line_of_action=np.broadcast_to(mean.line_of_action, (n_grid, n_if, 3)).copy(),
        quasi_static_force=ones
        * (mean.force if quasi_static_force is None else quasi_static_force)[None, :],
    )
