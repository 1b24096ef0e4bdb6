"""PNG plots of mesh parameters and responses, in the style of the seed paper's Figures 3-7.

Figures are built with matplotlib's object API on the Agg canvas (no display needed) and
returned; callers save them (``fig.savefig(path, dpi=...)``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Protocol

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

from solver.durability import DynamicFactorMap
from solver.linear import CampbellResult, FrequencyResponse, ModalResult
from solver.mesh_params import MeshTable
from solver.nltv.outputs import PointSummary
from solver.nltv.steady import SteadyState
from solver.nltv.sweep import SweepResult
from solver.nltv.system import NltvSystem

_MM = 1e3
_DEG = 180.0 / np.pi


def _masked(values: np.ndarray, contact: np.ndarray) -> np.ndarray:
    out = np.array(values, dtype=float)
    out[~contact] = np.nan
    return out


def mesh_parameters_figure(single: MeshTable, multi: MeshTable, n_points: int = 241) -> Figure:
    """Mesh point, line of action and stiffness against pinion roll angle over one mesh cycle.

    Single-point (black) and each multi-point slot (colours), like the seed's Figures 3 and 4.
    """
    phi = single.roll_angles[0] + np.linspace(0.0, single.mesh_pitch, n_points, endpoint=False)
    s, m = single.evaluate(phi), multi.evaluate(phi)
    x = (phi - phi[0]) * _DEG
    fig = Figure(figsize=(11, 8), layout="constrained")
    axes = fig.subplots(3, 3, sharex=True)
    for c, name in enumerate("xyz"):
        ax = axes[0, c]
        ax.plot(x, s.mesh_point[:, 0, c] * _MM, "k-", lw=2, label="single-point")
        for j, pair in enumerate(multi.pairs):
            ax.plot(
                x, _masked(m.mesh_point[:, j, c], m.in_contact[:, j]) * _MM, label=f"pair {pair}"
            )
        ax.set_ylabel(f"mesh point {name} (mm)")
        ax = axes[1, c]
        ax.plot(x, s.line_of_action[:, 0, c], "k-", lw=2)
        for j in range(multi.n_interfaces):
            ax.plot(x, _masked(m.line_of_action[:, j, c], m.in_contact[:, j]))
        ax.set_ylabel(f"LOA n{name}")
    axes[0, 0].legend(fontsize=7)
    ax = axes[2, 0]
    ax.plot(x, s.stiffness[:, 0] / 1e8, "k-", lw=2, label="single-point")
    for j, pair in enumerate(multi.pairs):
        ax.plot(x, _masked(m.stiffness[:, j], m.in_contact[:, j]) / 1e8, label=f"pair {pair}")
    ax.plot(x, m.stiffness.sum(axis=1) / 1e8, "k:", label="Σ pairs")
    ax.set_ylabel("mesh stiffness (1e8 N/m)")
    ax.legend(fontsize=7)
    ax = axes[2, 1]
    ax.plot(x, s.force[:, 0] / 1e3, "k-", lw=2)
    for j in range(multi.n_interfaces):
        ax.plot(x, _masked(m.force[:, j], m.in_contact[:, j]) / 1e3)
    ax.set_ylabel("quasi-static force (kN)")
    ax = axes[2, 2]
    ax.plot(x, (s.te_loaded[:, 0] - s.te_unloaded[:, 0]) * 1e6, "k-", lw=2)
    for j in range(multi.n_interfaces):
        ax.plot(x, _masked(m.te_loaded[:, j] - m.te_unloaded[:, j], m.in_contact[:, j]) * 1e6)
    ax.set_ylabel("mesh compression e_L − e_0 (µm)")
    for ax in axes[2]:
        ax.set_xlabel("pinion roll angle in the mesh cycle (deg)")
    fig.suptitle(f"Mesh parameters at {single.pinion_torque:g} N·m pinion torque")
    return fig


def frequency_response_figure(
    responses: Mapping[str, FrequencyResponse], pair_labels: Sequence[str] = ()
) -> Figure:
    """DTE, net mesh force and per-pair dynamic force amplitudes against mesh frequency.

    ``responses`` maps a label ("single-point", "multi-point") to a
    :class:`solver.linear.FrequencyResponse`.
    """
    fig = Figure(figsize=(11, 4), layout="constrained")
    ax_dte, ax_force, ax_pair = fig.subplots(1, 3)
    for label, fr in responses.items():
        f = np.asarray(fr.mesh_frequencies_hz)
        ax_dte.semilogy(f, np.abs(fr.angular_dte) * 1e6, label=label)
        ax_force.semilogy(f, np.abs(fr.net_force_loa) / 1e3, label=label)
    multi = [fr for fr in responses.values() if fr.mesh_force.shape[1] > 1]
    if multi:
        fr = multi[0]
        for j in range(fr.mesh_force.shape[1]):
            name = pair_labels[j] if j < len(pair_labels) else f"pair {j}"
            ax_pair.semilogy(fr.mesh_frequencies_hz, np.abs(fr.mesh_force[:, j]) / 1e3, label=name)
    ax_dte.set_ylabel("angular DTE amplitude (µrad, gear)")
    ax_force.set_ylabel("net dynamic mesh force (kN)")
    ax_pair.set_ylabel("dynamic force per tooth pair (kN)")
    for ax in (ax_dte, ax_force, ax_pair):
        ax.set_xlabel("mesh frequency (Hz)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def modes_figure(result: ModalResult) -> Figure:
    """Natural frequencies with each mode's mesh strain-energy fraction (bar height)."""
    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.subplots()
    f = result.natural_frequencies_hz
    ax.bar(np.arange(f.shape[0]), result.mesh_energy_fraction, color="tab:blue")
    ax.set_xticks(
        np.arange(f.shape[0]),
        [f"{x:.0f}\n{d}" for x, d in zip(f, result.dominant_dof, strict=True)],
        fontsize=7,
    )
    ax.set_xlabel("natural frequency (Hz) and dominant DOF")
    ax.set_ylabel("mesh strain-energy fraction")
    ax.set_ylim(0, 1)
    return fig


def campbell_figure(result: CampbellResult, teeth_pinion: int) -> Figure:
    """Damped natural frequencies against pinion speed, with the mesh-order line."""
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    rpm = result.pinion_speeds * 60.0 / (2.0 * np.pi)
    styles = {1: ("tab:red", "forward"), -1: ("tab:blue", "backward"), 0: ("0.4", "")}
    for r in range(result.natural_frequencies_hz.shape[1]):
        w = int(np.sign(np.sum(result.whirl[:, r])))
        colour, _ = styles[w]
        ax.plot(rpm, result.damped_frequencies_hz[:, r], color=colour, lw=1)
    ax.plot(rpm, rpm / 60.0 * teeth_pinion, "k--", label="mesh order (N_p × pinion speed)")
    for colour, name in (v for v in styles.values() if v[1]):
        ax.plot([], [], color=colour, label=f"{name} whirl")
    ax.set_xlabel("pinion speed (rpm)")
    ax.set_ylabel("damped natural frequency (Hz)")
    ax.legend(fontsize=8)
    return fig


def nltv_sweep_figure(
    freqs: np.ndarray, summaries: Mapping[str, Sequence[PointSummary]], result: SweepResult
) -> Figure:
    """NLTV sweep: DTE, dynamic mesh force, per-slot peak force, dynamic factor and separation
    against mesh frequency (seed Figures 8-11); hysteresis bands shaded."""
    fig = Figure(figsize=(11, 7), layout="constrained")
    (ax_dte, ax_force), (ax_pair, ax_kv) = fig.subplots(2, 2, sharex=True)
    for direction, points in summaries.items():
        style = {"down": "--"}.get(direction, "-")
        ax_dte.plot(freqs, [p.dte_rms * 1e6 for p in points], style, label=direction)
        ax_force.plot(freqs, [p.dynamic_force_rms / 1e3 for p in points], style, label=direction)
        ax_kv.plot(freqs, [p.dynamic_factor for p in points], style, label=f"K_v {direction}")
        ax_kv.plot(
            freqs, [p.separation_fraction for p in points], ":", label=f"separation {direction}"
        )
    first = next(iter(summaries.values()))
    n_if = first[0].interface_force_max.shape[0]
    for j in range(n_if):
        ax_pair.plot(freqs, [p.interface_force_max[j] / 1e3 for p in first], label=f"slot {j}")
    for lo, hi in result.hysteresis_hz:
        for ax in (ax_dte, ax_force, ax_pair, ax_kv):
            ax.axvspan(lo, hi, color="orange", alpha=0.2)
    ax_dte.set_ylabel("DTE RMS (µm)")
    ax_force.set_ylabel("dynamic mesh force RMS (kN)")
    ax_pair.set_ylabel("peak force per tooth-pair slot (kN)")
    ax_kv.set_ylabel("dynamic factor / separation fraction")
    for ax in (ax_dte, ax_force, ax_pair, ax_kv):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for ax in (ax_pair, ax_kv):
        ax.set_xlabel("mesh frequency (Hz)")
    return fig


def nltv_history_figure(
    system: NltvSystem, points: Sequence[SteadyState], n_cycles: int = 3
) -> Figure:
    """Time histories at chosen frequencies (seed Figures 12-13): slot and net mesh forces over
    a few mesh cycles, and the stitched force on one physical tooth pair over its engagement."""
    from solver.errors import SolverInputError
    from solver.nltv.history import tooth_force_history
    from solver.nltv.outputs import time_histories

    fig = Figure(figsize=(11, 3.2 * len(points)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(points), 2))
    for row, steady in zip(axes, points, strict=True):
        h = time_histories(system, steady)
        n = min(h.time.size, n_cycles * steady.steps_per_cycle)
        t_ms = h.time[:n] * 1e3
        row[0].plot(t_ms, h.net_force[:n] / 1e3, "k-", lw=2, label="net")
        slots = h.interface_force[:n] / 1e3
        slots[:: steady.steps_per_cycle] = np.nan  # slots relabel at each cycle start
        for j in range(slots.shape[1]):
            row[0].plot(t_ms, slots[:, j], label=f"slot {j}")
        row[0].set_title(f"{steady.mesh_frequency_hz:.0f} Hz: mesh forces", fontsize=9)
        row[0].set_xlabel("time (ms)")
        row[0].set_ylabel("force (kN)")
        row[0].legend(fontsize=7)
        try:
            tooth = tooth_force_history(system, steady)
        except SolverInputError as exc:
            row[1].text(0.5, 0.5, str(exc), ha="center", va="center", wrap=True, fontsize=8)
            continue
        psi = (tooth.roll_angle - tooth.roll_angle[0]) * _DEG
        row[1].plot(psi, tooth.force / 1e3, label="dynamic")
        row[1].plot(psi, tooth.quasi_static_force / 1e3, "--", label="quasi-static (LTCA)")
        row[1].set_title(f"tooth pair {tooth.pair} over its engagement", fontsize=9)
        row[1].set_xlabel("pinion roll angle from engagement start (deg)")
        row[1].set_ylabel("tooth-pair force (kN)")
        row[1].legend(fontsize=7)
    return fig


def run_points_figure(
    points: Mapping[str, Sequence[Mapping[str, float | None]]], title: str = ""
) -> Figure:
    """A run's summary table against mesh frequency, one curve per sweep direction: DTE (RMS
    and peak-to-peak), dynamic mesh force RMS, dynamic factor and separation fraction.

    ``points`` maps a direction to its rows (``mesh_frequency_hz``, ``dte_rms``, … in SI
    units; None where undefined), as the API's summary table gives them.
    """

    def column(rows: Sequence[Mapping[str, float | None]], name: str, scale: float) -> np.ndarray:
        values = [r[name] for r in rows]
        return np.array([np.nan if v is None else v * scale for v in values], float)

    fig = Figure(figsize=(11, 7), layout="constrained")
    (ax_dte, ax_force), (ax_kv, ax_sep) = fig.subplots(2, 2, sharex=True)
    for direction, rows in points.items():
        rows = sorted(rows, key=lambda r: r["mesh_frequency_hz"] or 0.0)
        f = column(rows, "mesh_frequency_hz", 1.0)
        style = {"down": "--"}.get(direction, "-")
        ax_dte.plot(f, column(rows, "dte_rms", 1e6), style, label=f"RMS {direction}")
        ax_dte.plot(f, column(rows, "dte_peak_to_peak", 1e6), ":", label=f"p-p {direction}")
        ax_force.plot(f, column(rows, "dynamic_force_rms", 1e-3), style, label=direction)
        ax_kv.plot(f, column(rows, "dynamic_factor", 1.0), style, label=direction)
        ax_sep.plot(f, column(rows, "separation_fraction", 1.0), style, label=direction)
    ax_dte.set_ylabel("DTE (µm)")
    ax_force.set_ylabel("dynamic mesh force RMS (kN)")
    ax_kv.set_ylabel("dynamic factor K_v")
    ax_sep.set_ylabel("separation fraction")
    for ax in (ax_dte, ax_force, ax_kv, ax_sep):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for ax in (ax_kv, ax_sep):
        ax.set_xlabel("mesh frequency (Hz)")
    if title:
        fig.suptitle(title)
    return fig


def tooth_history_figure(
    roll_angle: np.ndarray,
    force: np.ndarray,
    quasi_static_force: np.ndarray,
    *,
    pair: int,
    mesh_frequency_hz: float,
) -> Figure:
    """One tooth pair's dynamic and quasi-static force (N) against the pinion roll angle from
    its engagement start (rad), as stored per run, operating point and pair."""
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    psi = np.asarray(roll_angle) * _DEG
    ax.plot(psi, np.asarray(force) / 1e3, label="dynamic")
    ax.plot(psi, np.asarray(quasi_static_force) / 1e3, "--", label="quasi-static (LTCA)")
    ax.set_title(f"tooth pair {pair} at {mesh_frequency_hz:.0f} Hz mesh frequency", fontsize=9)
    ax.set_xlabel("pinion roll angle from engagement start (deg)")
    ax.set_ylabel("tooth-pair force (kN)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return fig


class ToothDamageSeries(Protocol):
    """Damage per tooth of one member, flank and failure mode over one block
    (:class:`solver.durability.ToothDamage` is one; so is a row group read from the database)."""

    @property
    def member(self) -> str: ...

    @property
    def flank(self) -> str: ...

    @property
    def mode(self) -> str: ...

    @property
    def damage(self) -> npt.NDArray[np.float64]: ...


def durability_damage_figure(series: Iterable[ToothDamageSeries], *, block_duration_s: float,
                             material: str) -> Figure:
    """Miner damage per block against tooth number (log scale), pinion above, gear below, one
    line per flank and mode (flanks never loaded are left out); block duration in s."""
    fig = Figure(figsize=(10, 6), layout="constrained")
    axes = fig.subplots(2, 1)
    items = list(series)
    for ax, member in zip(axes, ("pinion", "gear"), strict=True):
        for r in items:
            damage = np.asarray(r.damage, dtype=np.float64)
            if r.member != member or not np.any(damage > 0.0):
                continue
            style = "-o" if r.flank == "drive" else "--s"
            ax.semilogy(np.arange(damage.size), damage, style, ms=3,
                        label=f"{r.mode}, {r.flank} flank")
        ax.set_title(f"{member} teeth", fontsize=9)
        ax.set_xlabel("tooth")
        ax.set_ylabel("Miner damage per block")
        ax.grid(True, alpha=0.3, which="both")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(f"block {block_duration_s / 3600:g} h, {material}", fontsize=9)
    return fig


def dynamic_factor_map_figure(kv: DynamicFactorMap) -> Figure:
    """K_v as a pinion speed (rpm) × torque (N·m) map when the grid spans several of each,
    else K_v against speed per torque; contact loss (mesh or tooth) marked with red crosses."""
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.subplots()
    if kv.is_map:
        mesh = ax.pcolormesh(kv.pinion_speed_rpm, kv.pinion_torque, kv.dynamic_factor,
                             shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="K_v (peak dynamic / peak quasi-static tooth force)")
        t, s = np.nonzero(kv.contact_loss | kv.tooth_contact_loss)
        ax.plot(kv.pinion_speed_rpm[s], kv.pinion_torque[t], "rx", label="contact loss")
        ax.set_ylabel("pinion torque (N·m)")
    else:
        for i, torque in enumerate(kv.pinion_torque):
            row = kv.dynamic_factor[i]
            ok = kv.simulated[i]
            ax.plot(kv.pinion_speed_rpm[ok], row[ok], "-o", ms=3, label=f"{torque:g} N·m")
            lost = ok & (kv.contact_loss[i] | kv.tooth_contact_loss[i])
            ax.plot(kv.pinion_speed_rpm[lost], row[lost], "rx", ms=8)
        ax.set_ylabel("K_v (peak dynamic / peak quasi-static tooth force)")
    ax.set_xlabel("pinion speed (rpm)")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    return fig
