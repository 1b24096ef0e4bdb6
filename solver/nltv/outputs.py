"""Per-operating-point outputs of an NLTV steady state (docs/formulation.md §3.3, §5.4).

Everything is computed over the recorded samples of a :class:`~solver.nltv.steady.SteadyState`:
an integer number of mesh cycles (a multiple of the period for a period-n response), sampled at
each RK4 step start, the recording starting at a mesh-cycle start (roll φ_0, time 0). Harmonic
amplitudes therefore come from an FFT over integer periods, without a window: the k-th mesh
harmonic is FFT bin k · n_cycles exactly, with no leakage for a periodic response.

Definitions (t_i the samples, φ_i their roll angles, j the interfaces, B the backlash):

* translational DTE δ(t) = h_refᵀ q, with h_ref the stiffness-weighted mean h̃ of the system;
* gear-referred angular DTE θ_d(t) = (N_p/N_g) θ_pz − θ_gz;
* per-interface approach δ_j(t) = h̃_j(φ)ᵀ q and mesh deflection x_j = δ_j − e_j(φ);
* net mesh force F_net(t) = Σ_j F_j(t) L_j(φ) (3-vector, global frame) and its scalar
  F(t) = L̄ · F_net(t) along the stiffness-weighted mean line of action L̄ of the model (the
  same L̄ as :attr:`solver.linear.FrequencyResponse.net_force_loa`);
* the dynamic mesh force F(t) − F̄ (docs/formulation.md §5.4), F̄ the record mean;
* contact state of an interface inside its contact window (k_j(φ) > 0): drive (x_j > 0), gap
  (−B ≤ x_j ≤ 0), back (x_j < −B), the thresholds of the contact law
  (:mod:`solver.nltv.contact`) that the compiled kernel integrates.

Complex amplitudes X̂_k mean x(t) ≈ x̄ + Re Σ_k X̂_k exp(i k ω_m t), t from the recording start, so
with a harmonic TE they compare one to one with :func:`solver.linear.frequency_response`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.errors import SolverInputError
from solver.model import TH_E, TH_GZ, TH_PZ
from solver.nltv.contact import BACK_CONTACT as BACK_CONTACT  # contact-state codes
from solver.nltv.contact import DRIVE_CONTACT as DRIVE_CONTACT
from solver.nltv.contact import NO_CONTACT as NO_CONTACT
from solver.nltv.contact import contact_force_array, contact_state_array
from solver.nltv.steady import SteadyState
from solver.nltv.system import NltvSystem, StatusName
from solver.nltv.tables import MeshTimeTables
from solver.vocabulary import Regime

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]



def _freeze(obj: object) -> None:
    for value in vars(obj).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False


@dataclass(frozen=True, eq=False)
class TimeHistories:
    """Sampled signals of one steady state (what the CLI plots, seed Figures 12–13).

    n = recorded samples (``recorded_cycles · steps_per_cycle``), n_if interfaces.

    Attributes
    ----------
    time : ndarray, shape (n,), s
        From the start of the recording (a mesh-cycle start).
    roll_angle : ndarray, shape (n,), rad
        Nominal pinion roll angle φ = φ_0 + Ω_p t, unwrapped across cycles: the tables' roll angle
        at the sample's row plus m Δφ in the m-th recorded cycle.
    cycle : ndarray of int, shape (n,)
        Recorded mesh cycle m of each sample (0 first).
    dte : ndarray, shape (n,), m
        Translational DTE δ = h_refᵀ q.
    angular_dte : ndarray, shape (n,), rad
        Gear-referred angular DTE θ_d = (N_p/N_g) θ_pz − θ_gz.
    net_force : ndarray, shape (n,), N
        L̄ · F_net, the net mesh force along the mean line of action.
    net_force_vector : ndarray, shape (n, 3), N
        F_net = Σ_j F_j L_j(φ), force on the gear, global frame.
    interface_force : ndarray, shape (n, n_if), N
        F_j as integrated (elastic plus gated damping force).
    quasi_static_force : ndarray, shape (n, n_if), N
        F_j^qs(φ), the tables' quasi-static (LTCA) share at the sample's roll angle.
    interface_dte : ndarray, shape (n, n_if), m
        δ_j = h̃_j(φ)ᵀ q (0 where the slot is outside its contact window, as h̃_j is).
    deflection : ndarray, shape (n, n_if), m
        x_j = δ_j − e_j(φ), the argument of the backlash function.
    engaged : ndarray of bool, shape (n, n_if)
        Inside the contact window, k_j(φ) > 0.
    interface_force_left, net_force_left, net_force_vector_left : like the forces above
        Left limits at each sample: equal to the samples except where a tooth pair enters or
        leaves its contact window exactly there (its stiffness jumps on the step boundary).
        Averages over a recording use the trapezoid ½(left + right) at such jumps, so they
        converge at the integrator's order instead of the O(dt) of a rectangle rule.
    contact_state : ndarray of int8, shape (n, n_if)
        1 drive contact, 0 gap or outside the contact window (see ``engaged``), −1 back-side
        contact.
    """

    time: FloatArray
    roll_angle: FloatArray
    cycle: IntArray
    dte: FloatArray
    angular_dte: FloatArray
    net_force: FloatArray
    net_force_vector: FloatArray
    interface_force: FloatArray
    quasi_static_force: FloatArray
    interface_dte: FloatArray
    deflection: FloatArray
    engaged: BoolArray
    contact_state: npt.NDArray[np.int8]
    interface_force_left: FloatArray
    net_force_left: FloatArray
    net_force_vector_left: FloatArray

    def __post_init__(self) -> None:
        _freeze(self)

    @property
    def n_samples(self) -> int:
        """Number of samples n."""
        return int(self.time.shape[0])


@dataclass(frozen=True, eq=False)
class PointSummary:
    """Scalar and per-interface outputs of one operating point (docs/formulation.md §5.4).

    Statistics are over the whole recording (``recorded_cycles`` mesh cycles). "rms" of a signal
    is the RMS of its fluctuation (mean removed) unless said otherwise. n_if interfaces, n_h =
    ``n_harmonics`` mesh harmonics k = 1 … n_h.

    Attributes
    ----------
    mesh_frequency_hz : float, Hz
    pinion_speed_rpm : float, rpm
    status : {"periodic", "non_periodic", "max_cycles"}
        Copied from the steady state; for a status other than ``"periodic"`` the statistics
        describe the recorded window only and the harmonics leak.
    period : int
        Period in mesh cycles (0 when not periodic).
    cycles : int
        Mesh cycles integrated in all (shooting trajectories included).
    recorded_cycles : int
        Mesh cycles the statistics are taken over.
    newton_iterations : int
    floquet_modulus : float
        Largest non-rigid Floquet multiplier modulus (NaN without shooting).
    residual : float
        Last Poincaré distance, relative to the static state.
    message : str
    dte_mean, dte_rms, dte_peak_to_peak : float, m
        Translational DTE δ = h_refᵀ q: mean, RMS of δ − mean, max − min.
    angular_dte_mean, angular_dte_rms, angular_dte_peak_to_peak : float, rad
        Gear-referred angular DTE (N_p/N_g) θ_pz − θ_gz, same statistics.
    interface_dte_mean, interface_dte_rms, interface_dte_peak_to_peak : ndarray, shape (n_if,), m
        δ_j = h̃_j(φ)ᵀ q over the samples where interface j is engaged (k_j > 0); NaN for an
        interface that is never engaged.
    mean_force : float, N
        F̄, mean of the net force along the mean line of action, L̄ · F_net.
    dynamic_force_rms : float, N
        RMS of the dynamic mesh force F − F̄.
    dynamic_force_peak_to_peak : float, N
    max_force, min_force : float, N
        Extremes of L̄ · F_net.
    force_harmonics : ndarray, shape (n_h,), N
        Single-sided amplitudes |F̂_k| of L̄ · F_net at k f_m, k = 1 … n_h (a period-n response
        also has subharmonics at k f_m / n, not reported here).
    force_harmonic_phasors : ndarray of complex, shape (n_h,), N
        F̂_k, with F(t) ≈ F̄ + Re Σ_k F̂_k exp(i k ω_m t), t from the recording start.
    net_force_vector_mean : ndarray, shape (3,), N
        Mean of F_net (global frame).
    net_force_vector_phasors : ndarray of complex, shape (n_h, 3), N
        F̂_net^(k) per global component, same convention.
    dynamic_factor : float
        K_v = max_t F(t) / F̄ (NaN if F̄ ≤ 0).
    interface_force_max, interface_force_rms, interface_force_mean : ndarray, shape (n_if,), N
        Raw interface force F_j: maximum, RMS of F_j itself (not mean-removed: a slot force is
        dominated by the kinematic load sharing) and mean.
    interface_quasi_static_max : ndarray, shape (n_if,), N
        max_t F_j^qs(φ(t)).
    interface_increment_rms, interface_increment_max : ndarray, shape (n_if,), N
        Dynamic increment ΔF_j = F_j − F_j^qs(φ): RMS (not mean-removed) and max |ΔF_j|. F_j^qs
        is the tables' LTCA share at ``quasi_static_torque``; where that differs from
        ``pinion_torque`` the increment holds the load difference too. It also holds the
        load-sharing shift of the support deflections, which the LTCA does not see.
    interface_dynamic_factor : ndarray, shape (n_if,)
        max F_j / max F_j^qs; NaN where the quasi-static force is zero throughout.
    interface_force_projection : ndarray of complex, shape (n_if, n_h), N
        The seed paper's per-pair force in the frequency domain, F̂_j^(k) = L̄_j · F̂_net^(k), with
        L̄_j the interface's mean line of action (``model.mesh.line_of_action``); take ``abs``
        for magnitudes. Not unique: the L̄_j are not orthogonal, so these projections neither
        decompose F_net nor add up to it. ``interface_force_*`` and ``interface_increment_*``
        are the well-defined alternatives (docs/formulation.md §5.5).
    regime : {"no_impact", "single_sided", "double_sided"}
        docs/formulation.md §3.3 for the mesh as a whole: ``"double_sided"`` if any engaged
        interface reaches back-side contact (x_j < −B), else ``"single_sided"`` if the whole mesh
        separates at some sample (``separation_fraction`` > 0), else ``"no_impact"``. For a
        single-point mesh this is the classification of its x(t). A multi-point mesh can lose
        contact on one pair while the others carry the load (at the ends of an engagement,
        where the support deflections change the load sharing, even at low speed): that is
        in ``interface_regime``, not here.
    interface_regime : tuple of str, length n_if
        The same classification per interface over its engaged samples: ``"no_impact"`` if
        x_j > 0 throughout, ``"double_sided"`` if x_j < −B at some sample, else
        ``"single_sided"`` (the pair entered the gap inside its contact window).
    separation_fraction : float
        Fraction of the samples at which the whole mesh carries no force (no engaged interface
        in drive or back contact).
    back_contact : bool
        Back-side contact occurred (with the mirrored drive-side parameters of
        ``coast_model``, an approximation).
    back_contact_fraction : float
        Fraction of the samples with at least one interface in back-side contact.
    interface_engaged_fraction : ndarray, shape (n_if,)
        Fraction of the samples at which interface j is inside its contact window.
    interface_separation_fraction, interface_back_contact_fraction : ndarray, shape (n_if,)
        Fraction of interface j's *engaged* samples in the gap and in back-side contact (0 for
        an interface that is never engaged).
    interface_min_deflection : ndarray, shape (n_if,), m
        min x_j over the engaged samples (> 0: never separated); NaN if never engaged.
    backlash : float, m
        B used for the classification.
    coast_model : str
        How back-side contact is modelled.
    pinion_torque : float, N·m
        Engine torque T_e of the system.
    quasi_static_torque : float, N·m
        Torque the mesh parameters (and so F_j^qs) were synthesized at.
    """

    mesh_frequency_hz: float
    pinion_speed_rpm: float
    status: StatusName
    period: int
    cycles: int
    recorded_cycles: int
    newton_iterations: int
    floquet_modulus: float
    residual: float
    message: str
    dte_mean: float
    dte_rms: float
    dte_peak_to_peak: float
    angular_dte_mean: float
    angular_dte_rms: float
    angular_dte_peak_to_peak: float
    interface_dte_mean: FloatArray
    interface_dte_rms: FloatArray
    interface_dte_peak_to_peak: FloatArray
    mean_force: float
    dynamic_force_rms: float
    dynamic_force_peak_to_peak: float
    max_force: float
    min_force: float
    force_harmonics: FloatArray
    force_harmonic_phasors: ComplexArray
    net_force_vector_mean: FloatArray
    net_force_vector_phasors: ComplexArray
    dynamic_factor: float
    interface_force_max: FloatArray
    interface_force_rms: FloatArray
    interface_force_mean: FloatArray
    interface_quasi_static_max: FloatArray
    interface_increment_rms: FloatArray
    interface_increment_max: FloatArray
    interface_dynamic_factor: FloatArray
    interface_force_projection: ComplexArray
    regime: Regime
    interface_regime: tuple[Regime, ...]
    separation_fraction: float
    back_contact: bool
    back_contact_fraction: float
    interface_engaged_fraction: FloatArray
    interface_separation_fraction: FloatArray
    interface_back_contact_fraction: FloatArray
    interface_min_deflection: FloatArray
    backlash: float
    coast_model: str
    pinion_torque: float
    quasi_static_torque: float

    def __post_init__(self) -> None:
        _freeze(self)

    @property
    def n_harmonics(self) -> int:
        """Number of mesh harmonics n_h."""
        return int(self.force_harmonics.shape[0])


# --------------------------------------------------------------------------------------------
# Input checks shared with solver.nltv.history
# --------------------------------------------------------------------------------------------


def recording_tables(system: NltvSystem, steady: SteadyState) -> MeshTimeTables:
    """The mesh tables ``steady`` was integrated with, after checking that they fit.

    Parameters
    ----------
    system : NltvSystem
    steady : SteadyState
        A steady state of ``system``.

    Returns
    -------
    MeshTimeTables
        ``system.tables(steady.steps_per_cycle)``.

    Raises
    ------
    SolverInputError
        If the recording is empty, not a whole number of mesh cycles, its rows are not the step
        starts of consecutive cycles, or its shapes do not match the system.
    """
    n_steps = int(steady.steps_per_cycle)
    n = int(steady.state.shape[0])
    if n_steps < 1 or n == 0:
        raise SolverInputError(
            f"steady: the recording is empty ({n} samples, {n_steps} steps per cycle)"
        )
    if n % n_steps:
        raise SolverInputError(
            f"steady: {n} samples are not a whole number of mesh cycles of {n_steps} steps"
        )
    tables = system.tables(n_steps)
    n_if = tables.n_interfaces
    shapes = {
        "state": (steady.state.shape, (n, 28)),
        "force": (steady.force.shape, (n, n_if)),
        "time": (steady.time.shape, (n,)),
        "roll_rows": (steady.roll_rows.shape, (n,)),
    }
    for name, (got, want) in shapes.items():
        if tuple(got) != want:
            raise SolverInputError(
                f"steady.{name}: shape {tuple(got)} does not match the system, expected {want}"
            )
    expected_rows = 2 * (np.arange(n) % n_steps)
    if not np.array_equal(steady.roll_rows, expected_rows):
        raise SolverInputError(
            "steady.roll_rows: the recording must start at a mesh-cycle start and hold every "
            "step start of consecutive cycles"
        )
    return tables


def unwrapped_roll(tables: MeshTimeTables, steady: SteadyState) -> tuple[FloatArray, IntArray]:
    """(roll angle φ (n,) rad unwrapped across cycles, recorded cycle m (n,) int) per sample."""
    n = steady.state.shape[0]
    cycle = np.asarray(np.arange(n) // steady.steps_per_cycle, dtype=np.int64)
    roll = tables.roll_angles[steady.roll_rows] + cycle * tables.mesh_pitch
    return np.asarray(roll, dtype=np.float64), cycle


# --------------------------------------------------------------------------------------------
# Time histories
# --------------------------------------------------------------------------------------------


def _unit_rows(v: FloatArray) -> FloatArray:
    """``v`` (shape (..., 3)) scaled to unit length along the last axis; zero rows stay zero.

    The force of an interface is F_j along a *unit* L_j; data rounded to a few digits (the
    reference design's line of action is off unit length by 1.6e-7) would otherwise scale F_net.
    """
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.asarray(np.divide(v, norm, out=np.zeros_like(v), where=norm > 0.0))


def time_histories(system: NltvSystem, steady: SteadyState) -> TimeHistories:
    """Sampled DTEs, forces and contact states of a steady state.

    Parameters
    ----------
    system : NltvSystem
    steady : SteadyState
        Returned by :func:`solver.nltv.steady.solve_point` for ``system``.

    Returns
    -------
    TimeHistories

    Raises
    ------
    SolverInputError
        If ``steady`` does not fit ``system`` (see :func:`recording_tables`).
    """
    tables = recording_tables(system, steady)
    rows = steady.roll_rows
    q = steady.state[:, :14]
    roll, cycle = unwrapped_roll(tables, steady)
    force = np.array(steady.force, dtype=np.float64)
    loa = _unit_rows(tables.line_of_action[rows])
    net_vec = np.einsum("ns,nsk->nk", force, loa)
    interface_dte = np.einsum("nsd,nd->ns", tables.h[rows], q)
    deflection = interface_dte - tables.te[rows]
    engaged = tables.stiffness[rows] > 0.0
    state = contact_state_array(deflection, system.backlash)
    state[~engaged] = NO_CONTACT
    ratio = system.teeth_pinion / system.teeth_gear
    force_left, loa_left = _left_limit_forces(system, steady, tables)
    net_vec_left = np.einsum("ns,nsk->nk", force_left, loa_left)
    return TimeHistories(
        time=np.array(steady.time, dtype=np.float64),
        roll_angle=roll,
        cycle=cycle,
        dte=np.asarray(q @ system.h_reference, dtype=np.float64),
        angular_dte=np.asarray(ratio * q[:, TH_PZ] - q[:, TH_GZ], dtype=np.float64),
        net_force=np.asarray(net_vec @ system.model.mean_line_of_action, dtype=np.float64),
        net_force_vector=np.asarray(net_vec, dtype=np.float64),
        interface_force=force,
        quasi_static_force=np.array(tables.quasi_static_force[rows], dtype=np.float64),
        interface_dte=np.asarray(interface_dte, dtype=np.float64),
        deflection=np.asarray(deflection, dtype=np.float64),
        engaged=engaged,
        contact_state=state,
        interface_force_left=force_left,
        net_force_left=np.asarray(net_vec_left @ system.model.mean_line_of_action,
                                  dtype=np.float64),
        net_force_vector_left=np.asarray(net_vec_left, dtype=np.float64),
    )


def _left_limit_forces(system: NltvSystem, steady: SteadyState, tables: MeshTimeTables
                       ) -> tuple[FloatArray, FloatArray]:
    """Interface forces (n, n_if) and unit lines of action (n, n_if, 3) at each sample's left
    limit: the recorded state with the previous step's end parameters, through the kernel's
    contact law (:func:`solver.nltv.contact.contact_force_array`)."""
    ends = tables.step_ends()
    prev = (steady.roll_rows // 2 - 1) % steady.steps_per_cycle
    q, v = steady.state[:, :14], steady.state[:, 14:]
    h = ends.h[prev]
    x = np.einsum("nsd,nd->ns", h, q) - ends.te[prev]
    xd = np.einsum("nsd,nd->ns", h, v) - steady.pinion_speed * ends.te_slope[prev]
    k, c = ends.stiffness[prev], ends.damping[prev]
    f = contact_force_array(x, xd, k, c, system.backlash, steady.gate_damping)
    f = np.where(k > 0.0, f, 0.0)
    return np.asarray(f, dtype=np.float64), _unit_rows(ends.line_of_action[prev])


# --------------------------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------------------------


def mesh_harmonics(signal: npt.ArrayLike, n_cycles: int, n_harmonics: int) -> ComplexArray:
    """Complex amplitudes of mesh harmonics k = 1 … n_h of a record of whole mesh cycles.

    Parameters
    ----------
    signal : array_like, shape (n, ...)
        Uniform samples over ``n_cycles`` whole mesh cycles (first axis: time).
    n_cycles : int
        Mesh cycles in the record; harmonic k is FFT bin k · n_cycles.
    n_harmonics : int
        n_h ≥ 1, below the Nyquist order n / (2 n_cycles).

    Returns
    -------
    ndarray of complex, shape (n_h, ...)
        X̂_k such that x(t) ≈ x̄ + Re Σ_k X̂_k exp(i k ω_m t), t from the first sample.

    Raises
    ------
    SolverInputError
        If ``n_harmonics`` reaches the Nyquist order, or the samples do not split into
        ``n_cycles`` equal cycles.

    Examples
    --------
    >>> t = np.arange(64) / 32  # two cycles of 32 samples
    >>> x = 1.0 + 3.0 * np.cos(2 * np.pi * 2 * t - 0.25)
    >>> c = mesh_harmonics(x, 2, 3)
    >>> np.round(np.abs(c), 12).tolist(), round(float(np.angle(c[1])), 12)
    ([0.0, 3.0, 0.0], -0.25)
    """
    x = np.asarray(signal, dtype=np.float64)
    n = x.shape[0]
    if n_cycles < 1 or n % n_cycles:
        raise SolverInputError(
            f"n_cycles: {n} samples are not {n_cycles} whole mesh cycles of equal length"
        )
    nyquist = n // (2 * n_cycles)
    if n_harmonics >= nyquist:
        raise SolverInputError(
            f"n_harmonics: {n_harmonics} reaches the Nyquist order {nyquist} of "
            f"{n // n_cycles} samples per mesh cycle"
        )
    bins = n_cycles * np.arange(1, n_harmonics + 1)
    spec = np.fft.rfft(x, axis=0)[bins] * (2.0 / n)
    return np.asarray(spec, dtype=np.complex128)


def _masked_stats(
    values: FloatArray, mask: BoolArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per column over the rows where ``mask``: (mean, rms of fluctuation, peak-to-peak, min);
    NaN for a column with no such row."""
    count = mask.sum(axis=0)
    some = count > 0
    safe = np.maximum(count, 1)
    mean = np.where(mask, values, 0.0).sum(axis=0) / safe
    var = np.where(mask, (values - mean) ** 2, 0.0).sum(axis=0) / safe
    hi = np.where(mask, values, -np.inf).max(axis=0)
    lo = np.where(mask, values, np.inf).min(axis=0)
    nan = np.full(values.shape[1], np.nan)
    return (
        np.where(some, mean, nan),
        np.where(some, np.sqrt(var), nan),
        np.where(some, hi - lo, nan),
        np.where(some, lo, nan),
    )


def _rms(x: FloatArray, axis: int = 0) -> FloatArray:
    return np.asarray(np.sqrt(np.mean(np.square(x), axis=axis)), dtype=np.float64)


def _interface_regimes(
    contact_state: npt.NDArray[np.int8], engaged: BoolArray
) -> tuple[Regime, ...]:
    """Regime of each interface: back contact at some sample, else out of drive contact
    (gap) at some engaged sample, else none (the contact states of :class:`TimeHistories`)."""
    back = np.any(contact_state == BACK_CONTACT, axis=0)
    gap = np.any(engaged & (contact_state != DRIVE_CONTACT), axis=0)
    return tuple(
        "double_sided" if b else ("single_sided" if g else "no_impact")
        for b, g in zip(back.tolist(), gap.tolist(), strict=True)
    )


def summarize(system: NltvSystem, steady: SteadyState, *, n_harmonics: int = 5) -> PointSummary:
    """Reduce a steady state to the outputs of docs/formulation.md §5.4 (see :class:`PointSummary`).

    Parameters
    ----------
    system : NltvSystem
    steady : SteadyState
        Returned by :func:`solver.nltv.steady.solve_point` for ``system``.
    n_harmonics : int, default 5
        Mesh harmonics reported, k = 1 … n_h; n_h ≥ 1 and below the Nyquist order
        ``steady.steps_per_cycle // 2``.

    Returns
    -------
    PointSummary

    Raises
    ------
    SolverInputError
        On a bad ``n_harmonics`` or a ``steady`` that does not fit ``system``.

    Notes
    -----
    The quasi-static force F_j^qs is the tables' LTCA share (a constant mesh: the mean mesh's
    force) at the torque the mesh was synthesized for, ``quasi_static_torque``.
    """
    if isinstance(n_harmonics, bool) or not isinstance(n_harmonics, int | np.integer):
        raise SolverInputError(f"n_harmonics: must be an integer ≥ 1, got {n_harmonics!r}")
    if n_harmonics < 1:
        raise SolverInputError(f"n_harmonics: must be an integer ≥ 1, got {n_harmonics!r}")
    h = time_histories(system, steady)
    n_cycles = int(steady.recorded_cycles)
    n_h = int(n_harmonics)
    b = system.backlash

    # averages use the trapezoid ½(left + right) at jumps; extremes use both limits
    f = 0.5 * (h.net_force + h.net_force_left)
    f_both = np.concatenate([h.net_force, h.net_force_left])
    f_mean = float(np.mean(f))
    f_dyn = f - f_mean
    phasors = mesh_harmonics(f, n_cycles, n_h)
    vec_phasors = mesh_harmonics(0.5 * (h.net_force_vector + h.net_force_vector_left),
                                 n_cycles, n_h)

    fj, qs = 0.5 * (h.interface_force + h.interface_force_left), h.quasi_static_force
    increment = fj - qs
    qs_max = qs.max(axis=0)
    fj_max = np.maximum(h.interface_force.max(axis=0), h.interface_force_left.max(axis=0))
    dyn_factor = np.full(fj.shape[1], np.nan)
    np.divide(fj_max, qs_max, out=dyn_factor, where=qs_max > 0.0)
    projection = vec_phasors @ _unit_rows(system.model.mesh.line_of_action).T  # (n_h, n_if)

    engaged = h.engaged
    dte_mean_j, dte_rms_j, dte_pp_j, _ = _masked_stats(h.interface_dte, engaged)
    *_, x_min = _masked_stats(h.deflection, engaged)
    in_force = h.contact_state != NO_CONTACT
    gap = engaged & ~in_force
    back = h.contact_state == BACK_CONTACT
    n_engaged = np.maximum(engaged.sum(axis=0), 1)
    separated = ~in_force.any(axis=1)
    regime: Regime
    if back.any():
        regime = "double_sided"
    elif separated.any():
        regime = "single_sided"
    else:
        regime = "no_impact"

    def stats(x: FloatArray) -> tuple[float, float, float]:
        return float(np.mean(x)), float(np.std(x)), float(np.ptp(x))

    dte_mean, dte_std, dte_ptp = stats(h.dte)
    ang_mean, ang_std, ang_ptp = stats(h.angular_dte)
    return PointSummary(
        mesh_frequency_hz=float(steady.mesh_frequency_hz),
        pinion_speed_rpm=float(steady.pinion_speed * 60.0 / (2.0 * np.pi)),
        status=steady.status,
        period=int(steady.period),
        cycles=int(steady.cycles),
        recorded_cycles=n_cycles,
        newton_iterations=int(steady.newton_iterations),
        floquet_modulus=float(steady.floquet_modulus),
        residual=float(steady.residual),
        message=steady.message,
        dte_mean=dte_mean,
        dte_rms=dte_std,
        dte_peak_to_peak=dte_ptp,
        angular_dte_mean=ang_mean,
        angular_dte_rms=ang_std,
        angular_dte_peak_to_peak=ang_ptp,
        interface_dte_mean=dte_mean_j,
        interface_dte_rms=dte_rms_j,
        interface_dte_peak_to_peak=dte_pp_j,
        mean_force=f_mean,
        dynamic_force_rms=float(np.sqrt(np.mean(f_dyn**2))),
        dynamic_force_peak_to_peak=float(np.ptp(f_both)),
        max_force=float(np.max(f_both)),
        min_force=float(np.min(f_both)),
        force_harmonics=np.abs(phasors),
        force_harmonic_phasors=phasors,
        net_force_vector_mean=np.mean(0.5 * (h.net_force_vector + h.net_force_vector_left),
                                      axis=0),
        net_force_vector_phasors=vec_phasors,
        dynamic_factor=float(np.max(f_both) / f_mean) if f_mean > 0.0 else float("nan"),
        interface_force_max=fj_max,
        interface_force_rms=_rms(fj),
        interface_force_mean=np.mean(fj, axis=0),
        interface_quasi_static_max=qs_max,
        interface_increment_rms=_rms(increment),
        interface_increment_max=np.max(np.abs(increment), axis=0),
        interface_dynamic_factor=dyn_factor,
        interface_force_projection=np.ascontiguousarray(projection.T),
        regime=regime,
        interface_regime=_interface_regimes(h.contact_state, engaged),
        separation_fraction=float(np.mean(separated)),
        back_contact=bool(back.any()),
        back_contact_fraction=float(np.mean(back.any(axis=1))),
        interface_engaged_fraction=np.mean(engaged, axis=0),
        interface_separation_fraction=gap.sum(axis=0) / n_engaged,
        interface_back_contact_fraction=back.sum(axis=0) / n_engaged,
        interface_min_deflection=x_min,
        backlash=float(b),
        coast_model=system.coast_model,
        pinion_torque=float(system.load[TH_E]),
        quasi_static_torque=float(system.model.mesh.pinion_torque),
    )
