"""Physics proofs of the NLTV solver (docs/formulation.md §7 items 11–14 and 18).

Each test states its tolerance and why. Units SI. The systems are the reference design
(constant single-point mesh, a hand-built three-interface mean mesh, the built-in LTCA
multi-point table) and reductions of it built in ``tests/solver/nltv_cases.py`` (torsional
SDOF, free bodies, undamped copies, tables with a time-varying stiffness and directional
vector).

Signals are analysed over the integer number of recorded mesh cycles with a plain DFT (no
window), with time from the start of the recording, where the TE phase is zero.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np
import pytest
from scipy.integrate import simpson

from solver.design import Design
from solver.errors import SolverInputError
from solver.linear import contact_loss_band, frequency_response
from solver.mesh_params import MeanMesh, constant_mesh
from solver.model import static_equilibrium
from solver.nltv.steady import CHUNK_CYCLES, SteadyState, solve_point
from solver.nltv.system import NltvOptions, NltvSystem, build_nltv_system
from solver.nltv.tables import MeshTimeTables, tables_from_mean
from tests.solver.nltv_cases import (
    approach,
    backlash_energy,
    backlash_force,
    continuation,
    describing_function,
    dynamic_rms,
    free_bodies,
    harmonic,
    replace_system,
    single_term_hbm,
    three_point_mesh,
    torsional_sdof,
    undamped,
    with_damping,
)

pytestmark = pytest.mark.physics

LIGHT_TORQUE = 50.0  # N·m, the light-load case of docs/formulation.md §6.2
TE = 1e-6  # m, the unit TE of docs/formulation.md §6.2


def _peaks(freqs: np.ndarray, values: np.ndarray) -> np.ndarray:
    inner = (values[1:-1] > values[:-2]) & (values[1:-1] > values[2:])
    return np.asarray(freqs[1:-1][inner])


# --------------------------------------------------------------------------------------------
# §7.14 and §7.11(a): LTI ↔ NLTV without contact loss
# --------------------------------------------------------------------------------------------


def _mean_mesh(design: Design, kind: str) -> MeanMesh:
    return constant_mesh(design) if kind == "single" else three_point_mesh(design)


@pytest.mark.parametrize("kind", ["single", "multi"])
def test_nltv_mesh_harmonics_equal_lti_receptance(design: Design, kind: str) -> None:
    """§7.14: mean parameters, 1 µm TE, nominal load: NLTV harmonics = LTI receptance."""
    mesh = _mean_mesh(design, kind)
    model = build_nltv_system(design, mesh, te_amplitude=np.zeros(mesh.n_interfaces,
                                                                 dtype=complex)).model
    # every resonance peak of Σ_j |F̂_j| in 100–5000 Hz, plus both ends of the band
    grid = np.arange(100.0, 5000.0 + 1.0, 5.0)
    scan = frequency_response(model, grid, te_amplitude=TE)
    peaks = _peaks(grid, np.abs(scan.mesh_force).sum(axis=1))
    freqs = np.concatenate([[100.0], peaks, [5000.0]])
    assert freqs.size >= 6 and np.any((peaks > 3000.0) & (peaks < 3500.0))
    lti = frequency_response(model, freqs, te_amplitude=TE)
    system = build_nltv_system(design, mesh, te_amplitude=lti.te)
    for i, f in enumerate(freqs):
        steady = solve_point(system, float(f), NltvOptions(record_cycles=2))
        assert steady.status == "periodic" and steady.period == 1, (f, steady.message)
        x = approach(system, steady)
        assert x.min() > 0.0, f"contact loss at {f} Hz: the premise of §7.14 fails"
        dte = harmonic(steady.state[:, :14] @ system.model.h_tilde.T, steady)
        force = harmonic(steady.force, steady)
        # Complex amplitudes (magnitude and phase). Tolerance 1e-4, 100× tighter than the 1 %
        # of §7.14: the only difference between the two is RK4 truncation at ≥128 steps per
        # cycle (measured ≤ 1.3e-6), so 1e-4 leaves margin yet catches a phase slip of 1e-4 rad,
        # a missing gyroscopic or damping term, or a TE-rate error.
        np.testing.assert_allclose(dte, lti.dte[i], rtol=1e-4, atol=0, err_msg=f"DTE {f} Hz")
        np.testing.assert_allclose(force, lti.mesh_force[i], rtol=1e-4, atol=0,
                                   err_msg=f"mesh force {f} Hz")


@pytest.mark.parametrize("frequency", [417.0, 3267.0])
def test_no_impact_time_history_is_the_linear_solution(design: Design, frequency: float) -> None:
    """§7.11(a): without contact loss the whole NLTV state history is q_s + Re{Q̂ e^{iωt}}."""
    system = build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([TE + 0j]))
    lti = frequency_response(system.model, [frequency], te_amplitude=TE)
    steady = solve_point(system, frequency, NltvOptions(record_cycles=2))
    assert steady.status == "periodic"
    assert approach(system, steady).min() > 0.0
    omega = 2.0 * np.pi * frequency
    rot = np.exp(1j * omega * steady.time)[:, None]
    q_hat = lti.displacement[0][None, :]
    dyn = np.concatenate([np.real(q_hat * rot), np.real(1j * omega * q_hat * rot)], axis=1)
    linear = system.static_state[None, :] + dyn
    # Energy norm qᵀK̄q + q̇ᵀMq̇ of the sample-by-sample difference: blind only to the rigid
    # drivetrain angle, which a periodic orbit leaves free (its rate is compared). Same
    # reasoning as above for 1e-4 relative to the largest dynamic state.
    err = system.energy_norm(steady.state - linear)
    assert err.max() < 1e-4 * system.energy_norm(dyn).max()
    force = static_equilibrium(system.model).total_mesh_force + np.real(
        lti.mesh_force[0, 0] * rot[:, 0])
    assert np.abs(steady.force[:, 0] - force).max() < 1e-4 * abs(lti.mesh_force[0, 0])


# --------------------------------------------------------------------------------------------
# §7.11(b): contact loss begins where the linear force amplitude reaches the mean force
# --------------------------------------------------------------------------------------------


def _extremes(design: Design, f: float, te: float) -> tuple[float, float]:
    """(min approach x, min mesh force F) of the steady state at TE amplitude ``te``."""
    system = build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([te + 0j]),
                               pinion_torque=LIGHT_TORQUE)
    steady = solve_point(system, f, NltvOptions(record_cycles=1))
    x_min, f_min = float(approach(system, steady).min()), float(steady.force.min())
    # "still in contact" is only evidence once the orbit has converged; a zero force or a
    # separation, transient or steady, is contact loss
    assert (x_min < 0.0 or f_min <= 0.0) or steady.status == "periodic", steady.message
    return x_min, f_min


def _threshold(design: Design, f: float, a_lin: float, which: int) -> float:
    """Smallest TE amplitude (to 1e-4 · a_lin) with min x < 0 (which = 0) or min F ≤ 0 (1)."""
    lo, hi = 0.98 * a_lin, 1.02 * a_lin
    assert _extremes(design, f, lo)[which] > 0.0 >= _extremes(design, f, hi)[which]
    while hi - lo > 1e-4 * a_lin:
        mid = 0.5 * (lo + hi)
        if _extremes(design, f, mid)[which] <= 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("frequency", [1000.0, 3267.0])
def test_contact_loss_threshold_is_the_linear_prediction(design: Design,
                                                         frequency: float) -> None:
    """§7.11(b) at 50 N·m: bisection on the TE amplitude for the onset of contact loss."""
    system = build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([TE + 0j]),
                               pinion_torque=LIGHT_TORQUE)
    mean_force = static_equilibrium(system.model, LIGHT_TORQUE).total_mesh_force
    lti = frequency_response(system.model, [frequency], te_amplitude=TE)
    a_lin = mean_force / abs(lti.mesh_force[0, 0]) * TE  # |F̂_dyn(a)| = F̄
    k, c = system.model.mesh_stiffness[0], system.model.mesh_damping[0]
    a_elastic = a_lin * abs(1.0 + 1j * 2.0 * np.pi * frequency * c / k)  # |k x̂(a)| = F̄
    a_force = _threshold(design, frequency, a_lin, 1)
    a_sep = _threshold(design, frequency, a_lin, 0)
    # The flank unloads (F = k x + c ẋ reaches 0, where the kernel's clip takes over) exactly
    # when the linear dynamic force amplitude reaches F̄, the contact_loss_band predictor:
    # bisection 1e-4 plus the sampling of min F at ≥128 points per cycle (1 − cos(π/128) =
    # 3e-4 of the amplitude): 1e-3. Measured 3e-5 and 1e-4.
    assert abs(a_force / a_lin - 1.0) < 1e-3
    # Geometric separation (x < 0) needs the *elastic* part k x̂ to reach k x̄ = F̄, so
    # a_sep = a_lin √(1 + (ωc/k)²) (ζ = 0.03: +0.06 % at 1 kHz, +0.7 % at 3.27 kHz): within
    # 1 % of the LTI predictor, and within 1e-3 (same budget) of the elastic threshold.
    assert abs(a_sep / a_lin - 1.0) < 0.01
    assert abs(a_sep / a_elastic - 1.0) < 1e-3
    # the band predictor flips between just below and just above the threshold
    for factor, inside in ((0.99, False), (1.01, True)):
        r = frequency_response(system.model, [frequency], te_amplitude=factor * a_force)
        assert bool(contact_loss_band(r, mean_force).mask[0]) is inside


# --------------------------------------------------------------------------------------------
# §7.11(c), §7.18: softening jump and up/down hysteresis at light load and low damping
# --------------------------------------------------------------------------------------------

SWEEP_TE = 2e-6  # m, the light-load jump case of docs/formulation.md §6.2
SWEEP = np.arange(2800.0, 3700.0 + 1.0, 20.0)  # through the main mesh resonance (≈3.2 kHz)


@dataclass(frozen=True)
class Sweeps:
    system: NltvSystem
    up: list[SteadyState]
    down: list[SteadyState]  # in ascending frequency, like ``up``
    band: tuple[float, float]  # LTI contact-loss band at SWEEP_TE on the SWEEP grid


@pytest.fixture(scope="module")
def light_sweeps(design: Design) -> Sweeps:
    d = with_damping(design, mesh_ratio=0.01)
    system = build_nltv_system(d, constant_mesh(d), te_amplitude=np.array([SWEEP_TE + 0j]),
                               pinion_torque=LIGHT_TORQUE)
    opts = NltvOptions(record_cycles=2)
    up = continuation(system, SWEEP, opts)
    down = continuation(system, SWEEP[::-1], opts)[::-1]
    lti = frequency_response(system.model, SWEEP, te_amplitude=SWEEP_TE)
    mean_force = static_equilibrium(system.model, LIGHT_TORQUE).total_mesh_force
    (band,) = contact_loss_band(lti, mean_force).intervals
    return Sweeps(system, up, down, band)


def _rms_and_contact_loss(s: Sweeps, points: list[SteadyState]
                          ) -> tuple[np.ndarray, np.ndarray]:
    """RMS of the dynamic mesh force, and whether the force reaches 0 (contact lost)."""
    rms = np.array([dynamic_rms(p.force[:, 0]) for p in points])
    lost = np.array([p.force[:, 0].min() <= 0.0 for p in points])
    return rms, lost


def test_softening_jump_with_up_down_hysteresis(light_sweeps: Sweeps) -> None:
    s = light_sweeps
    up, up_lost = _rms_and_contact_loss(s, s.up)
    down, down_lost = _rms_and_contact_loss(s, s.down)
    # Up sweep: on the linear branch until the linear force amplitude reaches F̄, i.e. the
    # first point with contact loss is the first grid point of the LTI contact-loss band
    # (§7.11(b)).
    first_up = SWEEP[np.argmax(up_lost)]
    assert first_up == s.band[0]
    # The jump is upward on the up sweep there, and downward on the down sweep at a lower
    # frequency: the separated branch leans to low frequency (softening).
    i_up = int(np.argmax(np.diff(up)))  # largest rise, going up
    i_down = int(np.argmax(np.diff(down)))  # largest drop, going down (down[i+1] → down[i])
    assert SWEEP[i_up + 1] == first_up
    assert SWEEP[i_down] < SWEEP[i_up + 1] - 40.0  # at least two grid steps apart
    assert up[i_up + 1] > 1.3 * up[i_up] and down[i_down + 1] > 1.3 * down[i_down]
    # Hysteresis band: the down sweep loses contact where the up sweep does not. It is one
    # interval ending just below the up jump, and there the down sweep is far larger (the
    # resonant branch), by ≥ 30 % (measured 50–133 % at ζ_m = 0.01, 2.98–3.06 kHz).
    band = down_lost & ~up_lost
    idx = np.flatnonzero(band)
    assert idx.size >= 3 and np.all(np.diff(idx) == 1)
    assert SWEEP[idx[-1] + 1] == first_up and SWEEP[idx[0]] == SWEEP[i_down + 1]
    assert np.all(down[band] > 1.3 * up[band])
    # no contact loss on either sweep above the LTI band: the branch rejoins the linear one
    assert not np.any((up_lost | down_lost) & (SWEEP > s.band[1] + 20.0))


def test_up_and_down_sweeps_agree_outside_the_hysteresis_band(light_sweeps: Sweeps) -> None:
    """§7.18: outside the multi-solution band both sweeps find the same orbit, within 0.1 %."""
    s = light_sweeps
    up, up_lost = _rms_and_contact_loss(s, s.up)
    down, down_lost = _rms_and_contact_loss(s, s.down)
    outside = ~(down_lost & ~up_lost)
    periodic = np.array([a.status == "periodic" and b.status == "periodic"
                         for a, b in zip(s.up, s.down, strict=True)])
    # A non-periodic response (at the grazing jump it is genuinely so) has no unique RMS: only
    # points where both sweeps converged are compared, and they must be most of them.
    compare = outside & periodic
    assert compare.sum() >= 0.8 * outside.sum()
    rel = np.abs(up[compare] / down[compare] - 1.0)
    # 0.1 % (§7.18). Measured ≤ 5e-9 on the linear branches, but up to 4.6e-4 (3.22 kHz) on
    # the separated one: a Poincaré step < 1e-6 bounds the distance to the orbit only by
    # 1e-6 / (1 − |μ|), and the 67 Hz driveline mode has |μ| ≈ 0.9997 per cycle there.
    assert rel.max() < 1e-3, SWEEP[compare][np.argmax(rel)]


def test_period_one_contact_loss_branch_is_reported_periodic(light_sweeps: Sweeps) -> None:
    """The separated branch above the up jump is a stable period-1 orbit (finite-difference
    monodromy at the converged orbits: all non-rigid Floquet multipliers ≤ 0.9997): the
    default solve must report it periodic, not 'quasi-periodic or chaotic'. The grazing point
    and the next one are left out: there the response is genuinely non-periodic (Poincaré
    distance still 0.06–0.1 after 30 000 cycles at 3.07–3.08 kHz)."""
    s = light_sweeps
    _, up_lost = _rms_and_contact_loss(s, s.up)
    start = int(np.argmax(up_lost)) + 2
    bad = [(p.mesh_frequency_hz, p.status, f"{p.residual:.1e}") for p in s.up[start:]
           if p.status != "periodic" or p.period != 1]
    assert not bad, bad


# --------------------------------------------------------------------------------------------
# §7.11(d): single-term HBM (closed-form describing function) vs time integration
# --------------------------------------------------------------------------------------------


def test_describing_function_closed_form_matches_fft() -> None:
    """The helper used below is the §5 closed form: check it against an FFT of f."""
    backlash = 1e-4
    theta = 2.0 * np.pi * np.arange(4096) / 4096
    for xm, amp in ((8e-6, 5e-6), (8e-6, 20e-6), (-30e-6, 90e-6), (5e-6, 300e-6)):
        f = backlash_force(xm + amp * np.cos(theta), backlash)
        f0, f1 = describing_function(xm, amp, backlash)
        # the integrand has kinks, so the 4096-point rule is accurate to ~1e-7 of A
        assert abs(f0 - f.mean()) < 1e-6 * amp
        assert abs(f1 - 2.0 * np.mean(f * np.cos(theta))) < 1e-6 * amp


def test_single_term_hbm_matches_time_integration(design: Design) -> None:
    """Torsional SDOF (14-DOF model with a torsional-only mesh, shafts removed), 50 N·m,
    ζ_m = 0.05, 2 µm TE, ungated damper (as in the §5 equations), period-1 up sweep."""
    case = torsional_sdof(with_damping(design, mesh_ratio=0.05), 2e-6, LIGHT_TORQUE)
    opts = NltvOptions(record_cycles=4, gate_damping=False)
    freqs = np.arange(1450.0, 1900.0 + 1.0, 50.0)
    separated = 0
    for steady in continuation(case.system, freqs, opts):
        assert steady.status == "periodic" and steady.period == 1
        x = approach(case.system, steady)[:, 0]
        x1 = harmonic(x, steady)
        higher = sum(abs(harmonic(x, steady, n)) for n in (2, 3, 4)) / abs(x1)
        omega = 2.0 * np.pi * steady.mesh_frequency_hz
        _, amp, residual = single_term_hbm(case, omega, (float(x.mean()), float(abs(x1))))
        assert residual < 1e-10
        err = abs(abs(x1) / amp - 1.0)
        if x.min() > 0.0:
            # in contact throughout the system is linear and the single term is exact:
            # RK4 error only (1e-6 measured)
            assert err < 1e-4
            continue
        separated += 1
        # With separation the single-term HBM ignores the 2nd, 3rd… harmonics that the
        # kinks of f generate and that feed back on the fundamental, and the kernel clips
        # k x + c ẋ at 0 just before separation (1.6 % of the cycle here), which the closed
        # form does not: its error is of the order of the harmonic content (measured: error
        # 0.05–2.8 %, harmonics 0.5–6 %). Bound: the harmonic content, and never above 4 %.
        assert err < min(higher, 0.04), (steady.mesh_frequency_hz, err, higher)
        # the HBM must capture the nonlinearity: the linear amplitude is far off
        k, c, m = case.stiffness, case.damping, case.effective_mass
        linear = m * omega**2 * case.te_amplitude / abs(k - m * omega**2 + 1j * omega * c)
        assert abs(linear / amp - 1.0) > 5.0 * err
    assert separated >= 5  # the test is about the contact-loss regime


# --------------------------------------------------------------------------------------------
# §7.12: free flight inside the backlash gap
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("kind", "mesh_ratio", "gate"), [
    ("single", 0.0, True), ("multi", 0.0, True), ("single", 0.03, True), ("single", 0.03, False),
])
def test_free_flight_relative_velocity_is_constant(design: Design, kind: str, mesh_ratio: float,
                                                   gate: bool) -> None:
    """No supports, no shafts, no structural damping: inside the gap nothing acts, so every
    h̃_jᵀq̇ is constant and h̃_jᵀq linear in time. With a mesh damper it must stay so while the
    damper is gated by contact (§3.3); ungated, it must not (the check has teeth)."""
    d = with_damping(undamped(design), mesh_ratio=mesh_ratio)
    mesh = _mean_mesh(d, kind)
    n_if = mesh.n_interfaces
    system = free_bodies(build_nltv_system(d, mesh, te_amplitude=np.zeros(n_if, dtype=complex)))
    h = system.model.h_tilde
    b = system.backlash
    f, record = 1000.0, 4
    duration = (CHUNK_CYCLES + record + 1) / f  # solve_point integrates ≥ one chunk first
    rng = np.random.default_rng(7)
    # start mid-gap on every interface (least-norm q), small random velocities: each relative
    # velocity moves the approach by at most B/4 over the run
    q0 = np.linalg.lstsq(h, mesh.te_unloaded - 0.5 * b, rcond=None)[0]
    v0 = rng.standard_normal(14)
    v0 *= 0.25 * b / duration / np.abs(h @ v0).max()
    opts = NltvOptions(shooting=False, warmup_cycles=0, max_cycles=10, record_cycles=record,
                       gate_damping=gate)
    steady = solve_point(system, f, opts, y0=np.concatenate([q0, v0]))
    x = approach(system, steady)
    assert np.all((x > -b) & (x < 0.0))
    rel_v = steady.state[:, 14:] @ h.T
    rel_x = steady.state[:, :14] @ h.T
    t = steady.time[:, None]
    if gate or mesh_ratio == 0.0:
        assert np.all(steady.force == 0.0)  # nothing acts in the gap, exactly
        # round-off: the accelerations are exactly 0, so q̇ is unchanged and q advances by
        # dt·q̇ per step; 1e-12 of the velocity and of the gap
        assert np.abs(rel_v - (h @ v0)).max() < 1e-12 * np.abs(h @ v0).max()
        assert np.abs(rel_x - rel_x[0] - t * (h @ v0)).max() < 1e-12 * b
    else:
        # ungated, c ẋ acts in the gap: by the recording (after ≥ 16 cycles, 2ζω_n t ≈ 10) the
        # relative motion has been braked to almost nothing
        assert np.abs(rel_v).max() < 0.01 * np.abs(h @ v0).max()


# --------------------------------------------------------------------------------------------
# §7.13: energy conservation (constant mesh) and energy balance (time-varying mesh)
# --------------------------------------------------------------------------------------------


def _hamiltonian(system: NltvSystem, y: np.ndarray, k: np.ndarray, x: np.ndarray) -> np.ndarray:
    """T + V_support + Σ k_j V(x_j) − Q_extᵀq (the last is −W_ext for constant torques)."""
    q, v = y[..., :14], y[..., 14:]
    kinetic = 0.5 * np.einsum("...i,i,...i->...", v, 1.0 / system.minv, v)
    support = 0.5 * np.einsum("...i,ij,...j->...", q, system.stiffness, q)
    mesh = np.sum(k * backlash_energy(x, system.backlash), axis=-1)
    return np.asarray(kinetic + support + mesh - q @ system.load)


def _energy_drift(system: NltvSystem, y0: np.ndarray, n_steps: int) -> tuple[float, float]:
    """(max |H(t) − H(0)| / (H(0) − H_static), min approach) over 16 recorded cycles."""
    opts = NltvOptions(steps_per_cycle=n_steps, shooting=False, warmup_cycles=0, max_cycles=10,
                       record_cycles=16)
    steady = solve_point(system, 1000.0, opts, y0=y0)
    h = system.model.h_tilde
    k = system.model.mesh_stiffness
    energy = _hamiltonian(system, steady.state, k, approach(system, steady))
    e0 = _hamiltonian(system, y0, k, h @ y0[:14])
    e_static = _hamiltonian(system, system.static_state, k, h @ system.static_state[:14])
    return float(np.abs(energy - e0).max() / (e0 - e_static)), float(approach(system,
                                                                              steady).min())


@pytest.mark.parametrize(("torque", "kick", "regime"), [
    (300.0, 20e-6, "contact"), (LIGHT_TORQUE, 25e-6, "single-sided"),
    (LIGHT_TORQUE, 200e-6, "double-sided"),
])
def test_energy_is_conserved_with_constant_mesh(design: Design, torque: float, kick: float,
                                                regime: str) -> None:
    """C = 0, constant k, e = const, gyroscopic on (it does no work). Start displaced from the
    static state by δq ∝ M⁻¹h̃ (no rigid-mode content), changing the approach by ``kick``."""
    d = undamped(design)
    system = build_nltv_system(d, constant_mesh(d), te_amplitude=np.array([0j]),
                               pinion_torque=torque)
    h = system.model.h_tilde[0]
    dq = system.minv * h
    y0 = system.static_state.copy()
    y0[:14] += dq * kick / (h @ dq)
    drift, xmin = {}, {}
    for n in (128, 256, 1024):
        drift[n], xmin[n] = _energy_drift(system, y0, n)
    b = system.backlash
    assert {"contact": xmin[128] > 0.0, "single-sided": -b < xmin[128] < 0.0,
            "double-sided": xmin[128] < -b}[regime]
    if regime == "contact":
        # smooth: RK4's energy error on oscillatory modes is O((ω dt)⁶) per step, so the drift
        # over a fixed time falls ~dt⁵ (measured ×32 per halving). Bounds: 3e-3 of the
        # perturbation energy at 128 steps (measured 8.8e-4 — the stiffest modes at
        # ω_max dt = 0.16) and ≥ ×16 (dt⁴) per halving.
        assert drift[128] < 3e-3
        assert drift[128] / drift[256] > 16.0
        assert drift[1024] < 1e-6
    else:
        # The kinks of f at x = 0 and x = −B fall inside RK4 steps: those steps are accurate
        # to O(dt³) only, so the drift converges ~dt² on average (measured ×66–98 from 128 to
        # 1024 steps, irregular per halving because the kinks land anywhere in a step). Bounds:
        # 1e-2 at 128 steps (measured 5e-3) and ≥ ×20 over three halvings.
        assert drift[128] < 1e-2
        assert drift[128] / drift[1024] > 20.0


def _pumped_system(design: Design, torque: float, te: float) -> NltvSystem:
    """Undamped constant-mesh system whose tables get k(φ) = k̄ [1 + 0.05 cos N_pφ +
    0.02 cos 2N_pφ] (the TVMS of docs/formulation.md §6.2) and h̃(φ) = h̃̄ [1 + 0.01 sin N_pφ] (a
    ratio-preserving stand-in for a moving mesh point), with a harmonic TE of amplitude te."""
    d = undamped(design)
    base = build_nltv_system(d, constant_mesh(d), te_amplitude=np.array([te + 0j]),
                             pinion_torque=torque)
    mean = base.model.mesh
    n_p = base.teeth_pinion

    def make(n_grid: int) -> MeshTimeTables:
        t = tables_from_mean(mean, np.zeros(1), n_p, n_grid, np.array([te + 0j]))
        arg = n_p * t.roll_angles
        k = mean.stiffness[0] * (1.0 + 0.05 * np.cos(arg) + 0.02 * np.cos(2 * arg))
        dk = mean.stiffness[0] * n_p * (-0.05 * np.sin(arg) - 0.04 * np.sin(2 * arg))
        h = t.h * (1.0 + 0.01 * np.sin(arg))[:, None, None]
        return replace(t, stiffness=k[:, None], stiffness_slope=dk[:, None], h=h)

    return replace_system(base, _make_tables=make)


def _balance(system: NltvSystem, n_steps: int) -> dict[str, float]:
    """Energy balance closure along a trajectory from the (mean) static state.

    With C = 0 the model (kernel.py) implies, for H = T + V_support + Σ k_j V(x_j) − Q_extᵀq
    and x_j = h̃_j(φ)ᵀq − e_j(φ), φ̇ = Ω_p (G is skew and does no work):

        dH/dt = Σ_j [ ½ k̇_j f(x_j)² + F_j (ḣ_jᵀ q − ė_j) ],   F_j = k_j f(x_j)

    (the force does work −F_j h̃_jᵀq̇ on the bodies, while V changes with the full ẋ_j).
    Returns the closure |ΔH − ∫P dt| and the residual with each source term dropped, all
    relative to ∫|P| dt (Simpson on the step starts), plus the minimum approach.
    """
    f = 1000.0
    opts = NltvOptions(steps_per_cycle=n_steps, shooting=False, warmup_cycles=0, max_cycles=10,
                       record_cycles=16)
    steady = solve_point(system, f, opts)
    tb = system.tables(n_steps)
    rows = steady.roll_rows
    n_p = system.teeth_pinion
    q = steady.state[:, :14]
    k, dk = tb.stiffness[rows, 0], tb.stiffness_slope[rows, 0]
    de = tb.te_slope[rows, 0]
    h_mean = system.model.h_tilde[0]
    dh = (0.01 * n_p * np.cos(n_p * tb.roll_angles[rows]))[:, None] * h_mean[None, :]
    x = approach(system, steady)[:, 0]
    fx = backlash_force(x, system.backlash)
    force = k * fx
    # the recorded forces are the model's k f(x) at the same samples
    np.testing.assert_allclose(steady.force[:, 0], force, rtol=0,
                               atol=1e-9 * np.abs(force).max())
    energy = _hamiltonian(system, steady.state, k[:, None], x[:, None])
    omega_p = steady.pinion_speed
    terms = {
        "stiffness": omega_p * 0.5 * dk * fx**2,
        "h": omega_p * force * np.einsum("ni,ni->n", dh, q),
        "te": -omega_p * force * de,
    }
    n = q.shape[0] - (q.shape[0] - 1) % 2  # odd sample count for Simpson
    total = sum(terms.values())
    scale = float(np.sum(np.abs(total[:n])) * steady.dt)
    change = energy[n - 1] - energy[0]
    out = {"closure": abs(change - simpson(total[:n], dx=steady.dt)) / scale,
           "min_x": float(x.min()), "change": abs(change) / scale}
    for name, term in terms.items():
        out[f"without {name}"] = abs(change - simpson((total - term)[:n], dx=steady.dt)) / scale
    return out


def test_energy_balance_with_time_varying_mesh(design: Design) -> None:
    """§7.13(b): E is not conserved (parametric pumping) but obeys the balance of _balance."""
    system = _pumped_system(design, 300.0, TE)
    coarse, fine = _balance(system, 128), _balance(system, 256)
    assert coarse["min_x"] > 0.0  # smooth regime, no contact loss
    assert coarse["change"] > 0.01  # the energy does change: not a conservation test
    # RK4 and Simpson are both ≥ 4th order on this smooth trajectory: closure 3e-7 measured
    # at 128 steps, ×32 per halving. Bounds 1e-5 and ≥ ×16.
    assert coarse["closure"] < 1e-5
    assert coarse["closure"] / fine["closure"] > 16.0
    # every source term is needed: dropping one leaves a residual ≥ 1000× the closure
    # (measured 1e-2…1)
    for name in ("stiffness", "h", "te"):
        assert coarse[f"without {name}"] > 1e3 * coarse["closure"], name


def test_energy_balance_with_time_varying_mesh_and_contact_loss(design: Design) -> None:
    system = _pumped_system(design, LIGHT_TORQUE, 10e-6)
    out = _balance(system, 512)
    assert out["min_x"] < -system.backlash  # drive, gap and back contact all visited
    # The kinks of f in P(t) and inside RK4 steps make the quadrature and the integrator
    # second order near the switches, and irregular (a switch lands anywhere in a step):
    # closure 3.8e-4, 1.5e-4, 1.0e-5 measured at 128, 256, 512 steps. Bound 1e-3 at 512; the
    # smallest source term (the h rate, 2.6e-3 of the pumped energy) still shows above it.
    assert out["closure"] < 1e-3
    for name in ("stiffness", "h", "te"):
        assert out[f"without {name}"] > 20.0 * out["closure"], name


# --------------------------------------------------------------------------------------------
# §7.18: step halving and restart
# --------------------------------------------------------------------------------------------


def _net_force_rms(system: NltvSystem, steady: SteadyState) -> float:
    """RMS of the dynamic net mesh force along the mean LOA, L̄·Σ_j F_j L_j(φ) − mean."""
    loa = system.tables(steady.steps_per_cycle).line_of_action[steady.roll_rows]
    net = np.einsum("nj,nja,a->n", steady.force, loa, system.model.mean_line_of_action)
    return dynamic_rms(net)


def _halving_change(system: NltvSystem, f: float) -> float:
    n = system.steps_per_cycle(f, NltvOptions())
    rms = []
    for steps in (n, 2 * n):
        steady = solve_point(system, f, NltvOptions(steps_per_cycle=steps, record_cycles=4))
        assert steady.status == "periodic", (f, steps, steady.message)
        rms.append(_net_force_rms(system, steady))
    return abs(rms[1] / rms[0] - 1.0)


@pytest.fixture(scope="module")
def ltca_multi_system(design: Design) -> NltvSystem:
    from solver.ltca.builtin import generate_ltca
    from solver.synthesis import synthesize

    table = synthesize(generate_ltca(design, [300.0]), design, model="multi")
    return build_nltv_system(design, table)


@pytest.mark.parametrize("frequency", [1000.0, 3270.0])
def test_halving_dt_keeps_rms_multi_point_ltca(ltca_multi_system: NltvSystem,
                                               frequency: float) -> None:
    """§7.18 on the time-varying multi-point mesh of the reference design (built-in LTCA)."""
    assert _halving_change(ltca_multi_system, frequency) < 1e-3


@pytest.mark.parametrize("frequency", [3300.0, 3400.0])
def test_halving_dt_keeps_rms_contact_loss(design: Design, frequency: float) -> None:
    """§7.18 in the nonlinear regime: constant mesh, 50 N·m, 2 µm TE, separation each cycle.
    The switches cost RK4 its order (error ~dt² near them) but stay far inside 0.1 %
    (measured 3–4e-4)."""
    system = build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([2e-6 + 0j]),
                               pinion_torque=LIGHT_TORQUE)
    steady = solve_point(system, frequency, NltvOptions(record_cycles=1))
    assert approach(system, steady).min() < 0.0
    assert _halving_change(system, frequency) < 1e-3


def test_split_run_restart_is_bitwise(design: Design) -> None:
    """§7.18: stopping at an arbitrary cycle and restarting from the saved state reproduces
    the uninterrupted run bit for bit (the integrator is deterministic and stateless)."""
    from solver.ltca.builtin import generate_ltca
    from solver.synthesis import synthesize

    mesh = synthesize(generate_ltca(design, [300.0]), design, model="multi")
    system = build_nltv_system(design, mesh, pinion_torque=LIGHT_TORQUE)
    f = 3270.0
    plain = {"shooting": False, "warmup_cycles": 0, "max_cycles": 10}
    # each solve integrates one chunk of CHUNK_CYCLES cycles, then records
    whole = solve_point(system, f, NltvOptions(record_cycles=32, **plain))
    first = solve_point(system, f, NltvOptions(record_cycles=7, **plain))
    second = solve_point(system, f, NltvOptions(record_cycles=9, **plain), y0=first.final_state)
    n = whole.steps_per_cycle
    split = 7 + CHUNK_CYCLES  # the second run starts at cycle 16 + 7 and records from 16 + 23
    assert np.array_equal(first.state, whole.state[: 7 * n])
    assert np.array_equal(first.final_state, whole.state[7 * n])
    assert np.array_equal(second.state, whole.state[split * n:])
    assert np.array_equal(second.force, whole.force[split * n:])
    assert np.array_equal(second.final_state, whole.final_state)


# --------------------------------------------------------------------------------------------
# Options and status reporting
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("field", "value"), [
    ("min_steps_per_cycle", 4), ("max_phase_per_step", 0.0), ("max_phase_per_step", 3.0),
    ("max_phase_per_step", float("nan")), ("steps_per_cycle", 4), ("tolerance", 0.0),
    ("tolerance", 1.0), ("converged_cycles", 0), ("max_cycles", 5), ("max_period", 0),
    ("max_period", 17), ("record_cycles", 0), ("warmup_cycles", -1), ("newton_iterations", -1),
    # counts must be integers: a fractional one passes construction today and fails later
    # inside solve_point with an unlabelled TypeError
    ("steps_per_cycle", 200.5), ("record_cycles", 2.5), ("max_period", 2.5),
])
def test_options_reject_bad_values_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(SolverInputError, match=rf"NltvOptions\.{field}\b"):
        NltvOptions(**{field: value})


def test_unstable_forced_step_count_is_rejected_at_solve_time(design: Design) -> None:
    """RK4 is unstable for ω_max dt > 2.8: 8 steps per cycle at 500 Hz give ω_max dt ≈ 5."""
    system = build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([TE + 0j]))
    assert system.omega_max / (500.0 * 8) > 2.8
    with pytest.raises(SolverInputError, match=r"NltvOptions\.steps_per_cycle"):
        solve_point(system, 500.0, NltvOptions(steps_per_cycle=8))


def test_status_max_cycles_is_reported_with_a_message(design: Design) -> None:
    system = build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([TE + 0j]))
    steady = solve_point(system, 1000.0, NltvOptions(max_cycles=10, shooting=False))
    # from the static state the driveline transients need hundreds of cycles: still converging
    assert steady.status == "max_cycles" and steady.period == 0
    assert "still converging" in steady.message and re.search(r"\d+ cycles", steady.message)
    assert steady.recorded_cycles == NltvOptions().record_cycles  # still recorded, not dropped
    # the same point with shooting is periodic: the status reflects convergence, not the point
    assert solve_point(system, 1000.0).status == "periodic"


def test_slow_convergence_is_not_reported_non_periodic(design: Design) -> None:
    """Reference design, 50 N·m, 2 µm TE at 3.267 kHz (separation every cycle). Integrated long
    enough the response is a period-1 orbit; with the default max_cycles it has not converged
    yet (the 67 Hz driveline mode has ζ ≈ 0.005, a Floquet modulus ≈ 0.9997 per mesh cycle), so
    the honest status is 'max_cycles' (or 'periodic'), never 'quasi-periodic or chaotic'."""
    system = build_nltv_system(design, constant_mesh(design), te_amplitude=np.array([2e-6 + 0j]),
                               pinion_torque=LIGHT_TORQUE)
    f = 3267.0
    long = solve_point(system, f, NltvOptions(record_cycles=1, max_cycles=30000))
    assert long.status == "periodic" and long.period == 1
    assert approach(system, long).min() < 0.0
    default = solve_point(system, f, NltvOptions(record_cycles=1))
    assert default.status != "non_periodic", default.message
