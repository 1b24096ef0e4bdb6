"""The PNG figures say what they show: titles with the study, the run and its parameters;
markers on sweeps of fewer than 30 points; no axis range a quantity cannot take; K_v map
cells annotated and simulated points marked; one quantity per axes in the overlay."""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from service.durability.results import DamageSeries
from service.plots import (
    MARKER_POINTS,
    OverlayCurve,
    durability_damage_figure,
    dynamic_factor_map_figure,
    run_points_figure,
    run_subtitle,
    sweep_overlay_figure,
    tooth_history_figure,
)
from solver.durability import DynamicFactorMap

pytestmark = pytest.mark.unit


def _suptitle(fig: Figure) -> str:
    assert fig._suptitle is not None  # every figure is titled
    return str(fig._suptitle.get_text())


def _rows(n: int, direction_scale: float = 1.0) -> list[dict[str, float | None]]:
    f = np.linspace(500.0, 5000.0, n)
    return [{"mesh_frequency_hz": float(x), "dte_rms": 1e-6 * direction_scale,
             "dte_peak_to_peak": 3e-6, "dynamic_force_rms": 0.0, "dynamic_factor": 1.1,
             "separation_fraction": 0.0} for x in f]


def test_run_subtitle_names_the_run_and_its_parameters() -> None:
    assert run_subtitle(3, {"operating.pinion_torque": 400.0, "backlash": 0.0002}) == (
        "run 3: backlash=0.0002, operating.pinion_torque=400")
    assert run_subtitle(0, {}) == "run 0"


def test_run_plot_titles_markers_and_axis_ranges() -> None:
    fig = run_points_figure({"up": _rows(12), "down": _rows(12, 2.0)},
                            title="Sweep: study 'axle A'",
                            subtitle=run_subtitle(1, {"operating.pinion_torque": 300.0}))
    assert _suptitle(fig) == "Sweep: study 'axle A'\nrun 1: operating.pinion_torque=300"
    ax_dte, ax_force, ax_kv, ax_sep = fig.axes
    assert all(line.get_marker() == "o" for ax in fig.axes for line in ax.get_lines())
    assert ax_sep.get_ylim() == (0.0, 1.0)  # a fraction, whatever the data
    assert ax_force.get_ylim()[0] == 0.0  # all-zero force: not autoscaled below 0
    assert ax_dte.get_ylim()[0] >= 0.0 and ax_kv.get_ylim()[0] >= 0.0
    styles = {line.get_label(): line.get_linestyle() for line in ax_kv.get_lines()}
    assert styles == {"up": "-", "down": "--"}

    dense = run_points_figure({"independent": _rows(MARKER_POINTS)}, title="t")
    assert all(line.get_marker() in ("", "None", None) for line in dense.axes[0].get_lines())


def test_tooth_history_and_damage_figures_name_the_study() -> None:
    psi = np.linspace(0.0, 0.5, 20)
    fig = tooth_history_figure(psi, 1000.0 + psi, 900.0 + psi, pair=2, mesh_frequency_hz=1750.0,
                               direction="down", title="Tooth-pair force: study 'axle A'",
                               subtitle="run 0: operating.pinion_torque=200")
    assert "study 'axle A'" in _suptitle(fig) and "run 0" in _suptitle(fig)
    assert fig.axes[0].get_title() == "tooth pair 2 at 1750 Hz mesh frequency (down sweep)"
    assert fig.axes[0].get_ylim()[0] >= 0.0
    series = [DamageSeries("pinion", "drive", "bending", np.array([1e-6, 2e-6]))]
    fig = durability_damage_figure(series, block_duration_s=3600.0, material="steel",
                                   title="Durability: study 'axle A'")
    assert _suptitle(fig) == "Durability: study 'axle A'\ndamage per block of 1 h, steel"


def _kv(n_t: int, n_s: int) -> DynamicFactorMap:
    kv = 1.0 + 0.01 * np.arange(n_t * n_s, dtype=float).reshape(n_t, n_s)
    simulated = np.ones((n_t, n_s), dtype=bool)
    simulated[0, 0] = False
    kv[0, 0] = np.nan
    loss = np.zeros((n_t, n_s), dtype=bool)
    loss[-1, -1] = True
    return DynamicFactorMap(
        pinion_speed_rpm=np.linspace(1000.0, 5000.0, n_s),
        pinion_torque=np.linspace(100.0, 400.0, n_t), dynamic_factor=kv, simulated=simulated,
        contact_loss=loss, tooth_contact_loss=np.zeros((n_t, n_s), dtype=bool))


def test_kv_map_cells_are_annotated_and_simulated_points_marked() -> None:
    kv = _kv(3, 4)
    fig = dynamic_factor_map_figure(kv, title="K_v map: study 'axle A'")
    assert _suptitle(fig).startswith("K_v map: study 'axle A'")
    ax = fig.axes[0]
    texts = sorted(t.get_text() for t in ax.texts)
    expected = sorted(f"{v:.3f}" for v in kv.dynamic_factor[kv.simulated])
    assert texts == expected and len(texts) == 11
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert len(lines["simulated point"].get_xdata()) == 11
    assert list(lines["contact loss"].get_xdata()) == [5000.0]
    assert ax.get_xlim()[0] >= 0.0 and ax.get_ylim()[0] >= 0.0  # no negative speed or torque
    assert ax.get_xlabel() == "pinion speed (rpm)" and ax.get_ylabel() == "pinion torque (N·m)"


def test_kv_against_speed_for_one_torque_is_annotated_too() -> None:
    kv = _kv(1, 5)
    ax = dynamic_factor_map_figure(kv, title="K_v: study 'axle A'").axes[0]
    assert sorted(t.get_text() for t in ax.texts) == sorted(
        f"{v:.3f}" for v in kv.dynamic_factor[kv.simulated])
    assert ax.get_ylim()[0] >= 0.0


def _curve(index: int, value: Any, direction: str, n: int = 10,
           jumps: tuple[tuple[float, float, float], ...] = ()) -> OverlayCurve:
    f = np.linspace(500.0, 5000.0, n)
    return OverlayCurve(run_index=index, value=value, direction=direction,
                        mesh_frequency_hz=f, dte_rms=1e-6 * (1 + index) * np.ones(n),
                        dynamic_force_rms=500.0 * np.ones(n), dynamic_factor=np.full(n, 1.1),
                        max_pair_force=5000.0 * np.ones(n), jumps=jumps)


def test_overlay_one_quantity_per_axes_directions_jumps_and_colour_bar() -> None:
    f = np.linspace(500.0, 5000.0, 10)
    curves = [_curve(0, 200.0, "up", jumps=((f[3], f[4], 2.0),)),
              _curve(0, 200.0, "down", jumps=((f[6], f[5], 0.4),)),
              _curve(1, 400.0, "up"), _curve(1, 400.0, "down")]
    fig = sweep_overlay_figure(curves, color_by="operating.pinion_torque",
                               title="Sweep overlay: study 'axle A'", subtitle="2 runs",
                               hysteresis_hz=[(1000.0, 1500.0)])
    assert _suptitle(fig) == "Sweep overlay: study 'axle A'\n2 runs"
    panels = [ax for ax in fig.axes if ax.get_ylabel() != "operating.pinion_torque"]
    assert [ax.get_ylabel() for ax in panels] == [
        "DTE RMS (µm)", "net dynamic mesh force RMS (kN)", "dynamic factor K_v",
        "max per-tooth peak force (kN)"]
    assert all(ax.get_ylim()[0] >= 0.0 for ax in panels)
    for ax in panels:
        styles = [line.get_linestyle() for line in ax.get_lines() if len(line.get_xdata()) > 1]
        assert styles == ["-", "--", "-", "--"]  # up solid, down dashed, per run
        assert all(line.get_marker() == "o" for line in ax.get_lines()
                   if len(line.get_xdata()) > 1)
    jumps = [line for line in panels[0].get_lines() if line.get_marker() in ("^", "v")]
    assert [(j.get_marker(), float(j.get_xdata()[0])) for j in jumps] == [
        ("^", f[4]), ("v", f[5])]
    assert not any(line.get_marker() in ("^", "v") for ax in panels[1:]
                   for line in ax.get_lines())
    bars = [a for a in fig.axes if a.get_ylabel() == "operating.pinion_torque"]
    assert len(bars) == 1
    assert [t.get_text() for t in bars[0].get_yticklabels()] == ["200", "400"]
    legend = panels[0].get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()] == [
        "up sweep", "down sweep", "DTE jump (landing point)", "hysteresis band"]
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=100)
    assert imread(io.BytesIO(png.getvalue())).shape[:2] == (800, 1200)


def test_overlay_by_a_word_parameter_has_a_legend_per_value() -> None:
    curves = [_curve(0, "lapped", "independent", n=40), _curve(1, "ground", "independent", n=40)]
    fig = sweep_overlay_figure(curves, color_by="finish", title="Sweep overlay: study 'B'")
    ax = fig.axes[0]
    legend = ax.get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()] == [
        "independent sweep", "finish = lapped", "finish = ground"]
    assert len(fig.axes) == 4  # the four panels, no colour bar
    assert all(line.get_marker() in ("", "None", None) for line in ax.get_lines())


def test_titles_are_plain_text_even_with_dollar_signs() -> None:
    fig = run_points_figure({"independent": _rows(3)}, title="Sweep: study 'cost $5 or $6'",
                            subtitle="run 0: price=$")
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=50)  # mathtext would fail on an unbalanced "$"
    assert _suptitle(fig) == "Sweep: study 'cost \\$5 or \\$6'\nrun 0: price=\\$"
