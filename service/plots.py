"""PNG plots of mesh parameters and responses, in the style of the seed paper's Figures 3-7.

Figures are built with matplotlib's object API on the Agg canvas (no display needed) and
returned; callers save them (``fig.savefig(path, dpi=...)``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from solver.durability import DynamicFactorMap
from solver.linear import CampbellResult, FrequencyResponse, ModalResult
from solver.mesh_params import MeshTable
from solver.nltv.outputs import PointSummary
from solver.nltv.steady import SteadyState
from solver.nltv.sweep import SweepResult
from solver.nltv.system import NltvSystem

FloatArray = npt.NDArray[np.float64]
_MM = 1e3
_DEG = 180.0 / np.pi


#: Sweeps of fewer points than this draw a marker at every point.
MARKER_POINTS = 30


def _masked(values: np.ndarray, contact: np.ndarray) -> np.ndarray:
    out = np.array(values, dtype=float)
    out[~contact] = np.nan
    return out


def _marker(n_points: int) -> str:
    """A marker for a curve of ``n_points`` points: one per point below :data:`MARKER_POINTS`."""
    return "o" if n_points < MARKER_POINTS else ""


def _non_negative(*axes: Axes, top: float | None = None) -> None:
    """Axes of quantities that cannot be negative start at 0 (``top``: a fixed upper limit)."""
    for ax in axes:
        low, high = ax.get_ylim()
        if top is not None:
            ax.set_ylim(0.0, top)
        elif low < 0.0:
            ax.set_ylim(0.0, high if high > 0.0 else 1.0)


def _title(fig: Figure, title: str, subtitle: str = "") -> None:
    """The figure's title (what it shows) and, smaller, a subtitle (parameters, conditions);
    both plain text (a ``$`` in a study name is no mathtext)."""
    title, subtitle = title.replace("$", r"\$"), subtitle.replace("$", r"\$")
    if title and subtitle:
        fig.suptitle(f"{title}\n{subtitle}", fontsize=10)
    elif title or subtitle:
        fig.suptitle(title or subtitle, fontsize=10)


def run_subtitle(index: int, parameters: Mapping[str, object]) -> str:
    """``run 3: operating.pinion_torque=400, backlash=0.0002`` (a run's index and parameters)."""
    values = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in sorted(parameters.items()))
    return f"run {index}: {values}" if values else f"run {index}"


def mesh_parameters_figure(single: MeshTable, multi: MeshTable, n_points: int = 241, *,
                           title: str = "") -> Figure:
    """Mesh point, line of action and stiffness against pinion roll angle over one mesh cycle.

    Single-point (black) and each multi-point slot (colours), like the seed's Figures 3 and 4;
    ``title`` names the design (the torque is in the subtitle).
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
    _non_negative(axes[2, 0], axes[2, 1])
    _title(fig, title or "Mesh parameters",
           f"mesh parameters over one mesh cycle at {single.pinion_torque:g} N·m pinion torque")
    return fig


def frequency_response_figure(
    responses: Mapping[str, FrequencyResponse], pair_labels: Sequence[str] = (), *,
    title: str = "", subtitle: str = "",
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
    if multi:
        ax_pair.set_title(next(k for k, v in responses.items() if v is multi[0]), fontsize=9)
    for ax in (ax_dte, ax_force, ax_pair):
        ax.set_xlabel("mesh frequency (Hz)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_xlim(left=0.0)
    _title(fig, title or "Linear frequency response (LTI)", subtitle)
    return fig


def modes_figure(result: ModalResult, *, title: str = "", subtitle: str = "") -> Figure:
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
    _title(fig, title or "Natural frequencies and mesh strain energy", subtitle)
    return fig


def campbell_figure(result: CampbellResult, teeth_pinion: int, *, title: str = "",
                    subtitle: str = "") -> Figure:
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
    ax.set_xlim(left=0.0)
    _non_negative(ax)
    _title(fig, title or "Campbell diagram", subtitle)
    return fig


def nltv_sweep_figure(
    freqs: np.ndarray, summaries: Mapping[str, Sequence[PointSummary]], result: SweepResult, *,
    title: str = "", subtitle: str = "",
) -> Figure:
    """NLTV sweep: DTE (RMS, peak-to-peak), dynamic mesh force, per-slot peak force, dynamic
    factor and separation fraction (each on its own axes) against mesh frequency (seed
    Figures 8-11); jumps marked with triangles, hysteresis bands shaded."""
    fig = Figure(figsize=(11, 9), layout="constrained")
    axes = fig.subplots(3, 2, sharex=True)
    (ax_dte, ax_pp), (ax_force, ax_pair), (ax_kv, ax_sep) = axes
    f = np.asarray(freqs, dtype=float)
    mark = _marker(f.size)
    for direction, points in summaries.items():
        style = {"down": "--"}.get(direction, "-")
        kw = {"marker": mark, "ms": 3, "label": direction}
        ax_dte.plot(f, [p.dte_rms * 1e6 for p in points], style, **kw)
        ax_pp.plot(f, [p.dte_peak_to_peak * 1e6 for p in points], style, **kw)
        ax_force.plot(f, [p.dynamic_force_rms / 1e3 for p in points], style, **kw)
        ax_kv.plot(f, [p.dynamic_factor for p in points], style, **kw)
        ax_sep.plot(f, [p.separation_fraction for p in points], style, **kw)
    first = next(iter(summaries.values()))
    n_if = first[0].interface_force_max.shape[0]
    for j in range(n_if):
        ax_pair.plot(f, [p.interface_force_max[j] / 1e3 for p in first], marker=mark, ms=3,
                     label=f"slot {j}")
    for lo, hi in result.hysteresis_hz:
        for ax in axes.flat:
            ax.axvspan(lo, hi, color="orange", alpha=0.2)
    for k, jump in enumerate(result.jumps):
        i = int(np.argmin(np.abs(f - jump.to_hz)))
        swept = summaries.get(jump.direction)
        if swept is None:
            continue
        ax_dte.plot(jump.to_hz, swept[i].dte_rms * 1e6, "^" if jump.ratio > 1 else "v",
                    color="red", ms=8, label="jump" if k == 0 else None)
    ax_dte.set_ylabel("DTE RMS (µm)")
    ax_pp.set_ylabel("DTE peak-to-peak (µm)")
    ax_force.set_ylabel("dynamic mesh force RMS (kN)")
    ax_pair.set_ylabel("peak force per tooth-pair slot (kN)")
    ax_kv.set_ylabel("dynamic factor K_v")
    ax_sep.set_ylabel("separation fraction")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    _non_negative(ax_dte, ax_pp, ax_force, ax_pair, ax_kv)
    _non_negative(ax_sep, top=1.0)
    for ax in (ax_kv, ax_sep):
        ax.set_xlabel("mesh frequency (Hz)")
    _title(fig, title or "NLTV frequency sweep", subtitle)
    return fig


def nltv_history_figure(
    system: NltvSystem, points: Sequence[SteadyState], n_cycles: int = 3, *, title: str = "",
    subtitle: str = "",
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
        _non_negative(row[1])
    for ax in axes[:, 0]:
        _non_negative(ax)  # contact forces: compression only
    _title(fig, title or "NLTV time histories", subtitle)
    return fig


def run_points_figure(
    points: Mapping[str, Sequence[Mapping[str, float | None]]], title: str = "",
    subtitle: str = "",
) -> Figure:
    """A run's summary table against mesh frequency, one curve per sweep direction: DTE (RMS
    and peak-to-peak), dynamic mesh force RMS, dynamic factor and separation fraction.

    ``points`` maps a direction to its rows (``mesh_frequency_hz``, ``dte_rms``, … in SI
    units; None where undefined), as the API's summary table gives them; ``title`` names the
    study, ``subtitle`` the run and its parameters (:func:`run_subtitle`).
    """

    def column(rows: Sequence[Mapping[str, float | None]], name: str, scale: float) -> np.ndarray:
        values = [r[name] for r in rows]
        return np.array([np.nan if v is None else v * scale for v in values], float)

    fig = Figure(figsize=(11, 7), layout="constrained")
    (ax_dte, ax_force), (ax_kv, ax_sep) = fig.subplots(2, 2, sharex=True)
    order = sorted(points, key=lambda d: (list(DIRECTION_STYLES).index(d)
                                          if d in DIRECTION_STYLES else len(DIRECTION_STYLES)))
    for direction in order:
        rows = sorted(points[direction], key=lambda r: r["mesh_frequency_hz"] or 0.0)
        f = column(rows, "mesh_frequency_hz", 1.0)
        style = DIRECTION_STYLES.get(direction, "-")
        down = direction == "down"
        kw: dict[str, object] = {"marker": _marker(f.size), "ms": 5 if down else 3,
                                 "color": "tab:orange" if down else "tab:blue",
                                 "mfc": "none" if down else None}
        ax_dte.plot(f, column(rows, "dte_rms", 1e6), style, label=f"RMS {direction}", **kw)
        ax_dte.plot(f, column(rows, "dte_peak_to_peak", 1e6), ":", label=f"p-p {direction}",
                    **{**kw, "color": "tab:red" if down else "tab:purple"})
        ax_force.plot(f, column(rows, "dynamic_force_rms", 1e-3), style, label=direction, **kw)
        ax_kv.plot(f, column(rows, "dynamic_factor", 1.0), style, label=direction, **kw)
        ax_sep.plot(f, column(rows, "separation_fraction", 1.0), style, label=direction, **kw)
    ax_dte.set_ylabel("DTE (µm)")
    ax_force.set_ylabel("dynamic mesh force RMS (kN)")
    ax_kv.set_ylabel("dynamic factor K_v")
    ax_sep.set_ylabel("separation fraction")
    for ax in (ax_dte, ax_force, ax_kv, ax_sep):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    _non_negative(ax_dte, ax_force, ax_kv)
    _non_negative(ax_sep, top=1.0)
    for ax in (ax_kv, ax_sep):
        ax.set_xlabel("mesh frequency (Hz)")
    _title(fig, title or "Run sweep", subtitle)
    return fig


def tooth_history_figure(
    roll_angle: np.ndarray,
    force: np.ndarray,
    quasi_static_force: np.ndarray,
    *,
    pair: int,
    mesh_frequency_hz: float,
    direction: str = "",
    title: str = "",
    subtitle: str = "",
) -> Figure:
    """One tooth pair's dynamic and quasi-static force (N) against the pinion roll angle from
    its engagement start (rad), as stored per run, operating point and pair; ``title`` names
    the study, ``subtitle`` the run and its parameters."""
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    psi = np.asarray(roll_angle) * _DEG
    ax.plot(psi, np.asarray(force) / 1e3, label="dynamic")
    ax.plot(psi, np.asarray(quasi_static_force) / 1e3, "--", label="quasi-static (LTCA)")
    swept = f" ({direction} sweep)" if direction and direction != "independent" else ""
    ax.set_title(f"tooth pair {pair} at {mesh_frequency_hz:.0f} Hz mesh frequency{swept}",
                 fontsize=9)
    ax.set_xlabel("pinion roll angle from engagement start (deg)")
    ax.set_ylabel("tooth-pair force (kN)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    _non_negative(ax)
    _title(fig, title or "Tooth-pair force over one engagement", subtitle)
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
                             material: str, title: str = "") -> Figure:
    """Miner damage per block against tooth number (log scale), pinion above, gear below, one
    line per flank and mode (flanks never loaded are left out); block duration in s;
    ``title`` names the study (or run) analysed."""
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
    _title(fig, title or "Miner damage per tooth",
           f"damage per block of {block_duration_s / 3600:g} h, {material}")
    return fig


#: Most speeds of a K_v map whose cells are annotated with their values.
MAP_ANNOTATION_COLUMNS = 40


def dynamic_factor_map_figure(kv: DynamicFactorMap, *, title: str = "") -> Figure:
    """K_v as a pinion speed (rpm) × torque (N·m) map when the grid spans several of each
    (each simulated cell marked and annotated with its value), else K_v against speed per
    torque; contact loss (mesh or tooth) marked with red crosses; ``title`` names the study."""
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax = fig.subplots()
    lost_mask = kv.contact_loss | kv.tooth_contact_loss
    if kv.is_map:
        mesh = ax.pcolormesh(kv.pinion_speed_rpm, kv.pinion_torque, kv.dynamic_factor,
                             shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="K_v (peak dynamic / peak quasi-static tooth force)")
        t, s = np.nonzero(kv.simulated)
        ax.plot(kv.pinion_speed_rpm[s], kv.pinion_torque[t], "o", mfc="white", mec="black",
                ms=5, ls="", label="simulated point")
        values = kv.dynamic_factor[np.isfinite(kv.dynamic_factor)]
        middle = float(np.mean([values.min(), values.max()])) if values.size else 0.0
        # a value under each simulated point: upright while the cells are wide enough,
        # turned on its side for many speeds, left out past MAP_ANNOTATION_COLUMNS
        crowded = kv.pinion_speed_rpm.size > 10
        for ti, si in zip(t, s, strict=True):
            value = kv.dynamic_factor[ti, si]
            if np.isfinite(value) and kv.pinion_speed_rpm.size <= MAP_ANNOTATION_COLUMNS:
                ax.annotate(f"{value:.3f}", (kv.pinion_speed_rpm[si], kv.pinion_torque[ti]),
                            xytext=(0, -6), textcoords="offset points", ha="center", va="top",
                            rotation=90 if crowded else 0, fontsize=6 if crowded else 8,
                            color="white" if value < middle else "black")
        t, s = np.nonzero(lost_mask)
        ax.plot(kv.pinion_speed_rpm[s], kv.pinion_torque[t], "rx", ms=9, ls="",
                label="contact loss")
        ax.set_ylabel("pinion torque (N·m)")
        if np.all(kv.pinion_torque >= 0.0):
            ax.set_ylim(bottom=max(0.0, ax.get_ylim()[0]))
    else:
        for i, torque in enumerate(kv.pinion_torque):
            row = kv.dynamic_factor[i]
            ok = kv.simulated[i]
            ax.plot(kv.pinion_speed_rpm[ok], row[ok], "-o", ms=4, label=f"{torque:g} N·m")
            for speed, value in zip(kv.pinion_speed_rpm[ok], row[ok], strict=True):
                if np.isfinite(value) and np.count_nonzero(ok) < MARKER_POINTS:
                    ax.annotate(f"{value:.3f}", (speed, value), xytext=(0, 5),
                                textcoords="offset points", ha="center", fontsize=7)
            lost = ok & lost_mask[i]
            ax.plot(kv.pinion_speed_rpm[lost], row[lost], "rx", ms=9, ls="",
                    label="contact loss" if i == 0 and lost.any() else None)
        ax.set_ylabel("K_v (peak dynamic / peak quasi-static tooth force)")
        _non_negative(ax)
    ax.set_xlabel("pinion speed (rpm)")
    ax.set_xlim(left=max(0.0, ax.get_xlim()[0]))
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    torques = ", ".join(f"{t:g}" for t in kv.pinion_torque)
    _title(fig, title or "Dynamic factor K_v", "K_v over pinion speed and torque" if kv.is_map
           else f"K_v against pinion speed at {torques} N·m pinion torque")
    return fig


@dataclass(frozen=True, eq=False)
class OverlayCurve:
    """One run's sweep in one direction, for :func:`sweep_overlay_figure`.

    Arrays of shape (n,) in ascending mesh frequency (Hz), SI units: DTE RMS (m), net dynamic
    mesh force RMS (N), dynamic factor (1), largest per-tooth-pair peak force (N); NaN where
    undefined. ``value`` is the run's value of the colour-by parameter; ``jumps`` the (from
    Hz, to Hz, DTE RMS ratio to/from) of each jump of this sweep.
    """

    run_index: int
    value: object
    direction: str
    mesh_frequency_hz: FloatArray
    dte_rms: FloatArray
    dynamic_force_rms: FloatArray
    dynamic_factor: FloatArray
    max_pair_force: FloatArray
    jumps: tuple[tuple[float, float, float], ...] = ()


#: Line style per sweep direction in overlays (up and independent solid, down dashed).
DIRECTION_STYLES = {"independent": "-", "up": "-", "down": "--", "lti": "-."}


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def sweep_overlay_figure(curves: Sequence[OverlayCurve], *, color_by: str, title: str,
                         subtitle: str = "",
                         hysteresis_hz: Sequence[tuple[float, float]] = ()) -> Figure:
    """A study's runs overlaid against mesh frequency: DTE RMS, net dynamic force RMS, dynamic
    factor and largest per-tooth peak force, each on its own axes; one colour per run from its
    ``color_by`` value (a colour bar for numbers, a legend otherwise), up sweeps solid and down
    sweeps dashed, jumps of the DTE RMS marked on its axes where the sweep lands (▲ a jump up,
    ▼ down) and hysteresis bands shaded."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(12, 8), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    panels = (("dte_rms", 1e6, "DTE RMS (µm)"),
              ("dynamic_force_rms", 1e-3, "net dynamic mesh force RMS (kN)"),
              ("dynamic_factor", 1.0, "dynamic factor K_v"),
              ("max_pair_force", 1e-3, "max per-tooth peak force (kN)"))
    values = [c.value for c in curves]
    numeric = bool(values) and all(_is_number(v) for v in values)
    norm = None
    if numeric:
        numbers = [float(v) for v in values]  # type: ignore[arg-type]
        low, high = min(numbers), max(numbers)
        norm = Normalize(low, high if high > low else low + 1.0)
        # viridis without its pale yellow end, which vanishes on white
        cmap = ListedColormap(colormaps["viridis"](np.linspace(0.0, 0.85, 256)))

        def colour(value: object) -> tuple[float, float, float, float]:
            rgba: tuple[float, float, float, float] = cmap(norm(float(value)))  # type: ignore[arg-type]
            return rgba
    else:
        palette = colormaps["tab10"]
        order = list(dict.fromkeys(str(v) for v in values))

        def colour(value: object) -> tuple[float, float, float, float]:
            rgba: tuple[float, float, float, float] = palette(order.index(str(value)) % 10)
            return rgba

    jumped = False
    for curve in curves:
        f = np.asarray(curve.mesh_frequency_hz, dtype=float)
        style = DIRECTION_STYLES.get(curve.direction, "-")
        c = colour(curve.value)
        for ax, (name, scale, _) in zip(axes.flat, panels, strict=True):
            y = np.asarray(getattr(curve, name), dtype=float) * scale
            ax.plot(f, y, style, color=c, marker=_marker(f.size), ms=3, lw=1.2)
        y = np.asarray(curve.dte_rms, dtype=float) * 1e6
        for _, to_hz, ratio in curve.jumps:
            i = int(np.argmin(np.abs(f - to_hz)))
            axes[0, 0].plot(f[i], y[i], "^" if ratio > 1.0 else "v", color=c, mec="red",
                            mew=1.2, ms=8, ls="")
            jumped = True
    for lo, hi in hysteresis_hz:
        for ax in axes.flat:
            ax.axvspan(lo, hi, color="orange", alpha=0.15, lw=0)
    for ax, (_, _, label) in zip(axes.flat, panels, strict=True):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    _non_negative(*axes.flat)
    for ax in axes[1]:
        ax.set_xlabel("mesh frequency (Hz)")
    directions = list(dict.fromkeys(c.direction for c in curves))
    handles: list[object] = [Line2D([], [], color="0.3", ls=DIRECTION_STYLES.get(d, "-"),
                                    label=f"{d} sweep") for d in directions]
    if jumped:
        handles.append(Line2D([], [], marker="^", color="0.5", mec="red", mew=1.5, ls="",
                              ms=8, label="DTE jump (landing point)"))
    if hysteresis_hz:
        from matplotlib.patches import Patch

        handles.append(Patch(color="orange", alpha=0.3, label="hysteresis band"))
    if not numeric:
        handles += [Line2D([], [], color=colour(v), label=f"{color_by} = {v}")
                    for v in dict.fromkeys(str(v) for v in values)]
    if handles:
        axes[0, 0].legend(handles=handles, fontsize=7)
    if numeric and norm is not None:
        bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes, label=color_by,
                           shrink=0.8)
        distinct = sorted({float(v) for v in values})  # type: ignore[arg-type]
        if len(distinct) <= 12:
            bar.set_ticks(distinct, labels=[f"{v:g}" for v in distinct])
    _title(fig, title, subtitle)
    return fig


def sensitivity_figure(method: str, parameters: Sequence[str],
                       indices: Mapping[str, Mapping[str, float | None]], *, title: str,
                       subtitle: str = "") -> Figure:
    """Bars of sensitivity indices per parameter: Sobol' ``S1`` and ``ST`` with their
    confidence half-widths as whiskers (``method`` 'saltelli'), or Morris ``mu_star`` with
    whiskers of ``mu_star_conf`` beside ``sigma`` ('morris'); a None index is drawn as 0 and
    marked 'n/a'. ``indices[path][name]`` as :class:`service.sensitivity.Sensitivity` gives."""
    bars = (("S1", "S1_conf", "first order S1"), ("ST", "ST_conf", "total ST")) \
        if method == "saltelli" else (("mu_star", "mu_star_conf", "μ*"), ("sigma", None, "σ"))
    # wide enough for its title (about 0.085 in per character at the title's 10 pt)
    longest = max((len(line) for line in f"{title}\n{subtitle}".splitlines()), default=0)
    fig = Figure(figsize=(max(6.0, 1.2 * len(parameters) + 3, 0.085 * longest), 4.5),
                 layout="constrained")
    ax = fig.subplots()
    x = np.arange(len(parameters), dtype=float)
    width = 0.38
    for k, (name, conf, label) in enumerate(bars):
        values = [indices[p].get(name) for p in parameters]
        errors = [indices[p].get(conf) if conf else None for p in parameters]
        heights = [v if v is not None else 0.0 for v in values]
        yerr = [e if e is not None else 0.0 for e in errors] if conf else None
        offset = (k - 0.5) * width
        ax.bar(x + offset, heights, width, yerr=yerr, capsize=4, label=label)
        for xi, v in zip(x + offset, values, strict=True):
            if v is None:
                ax.annotate("n/a", (xi, 0.0), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, list(parameters), rotation=15 if len(parameters) > 3 else 0, fontsize=8)
    ax.set_ylabel("Sobol' index" if method == "saltelli" else "elementary effect")
    ax.axhline(0.0, color="black", lw=0.6)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    _title(fig, title, subtitle)
    return fig
