"""A study's design-review report and its overlay plot.

:func:`render_study_report` writes ONE self-contained HTML document (CSS inline, every image a
base64 PNG data URI, no script, no external reference): the study and its provenance (design
hash, solver version, mesh/LTCA source, created time, parameters), the mesh parameters of the
base design, the sweep overlays of every run with jumps marked, the runs table with its
figures of merit, and, when a durability analysis of the study succeeded, the K_v map and the
damage table (worst teeth, lives, safety factors). The template is
``service/web/templates/report.html`` (Jinja2, autoescaped).

:func:`study_overlay` gathers the curves the overlay plot (``…/plots/sweep-overlay.png``) and
the report draw: one :class:`~service.plots.OverlayCurve` per run and sweep direction, with the
jumps and hysteresis bands the solver's rule finds in the stored summary rows
(:func:`service.kpis.run_curves`). SI units throughout; the plots and tables scale them.
"""

from __future__ import annotations

import base64
import io
import math
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from jinja2 import Environment, FileSystemLoader, select_autoescape
from matplotlib.figure import Figure
from sqlalchemy import select
from sqlalchemy.orm import Session

from service.db.models import (
    Design,
    DurabilityAnalysis,
    DurabilityDamage,
    LtcaDataset,
    Run,
    Study,
)
from service.durability.results import damage_series, stored_dynamic_factor_map, worst_teeth
from service.export import hypodyn_version
from service.kpis import KPI_COLUMNS, RunCurves, run_kpis
from service.kpis import study_curves as kpi_curves
from service.lifecycle import AnalysisState
from service.plots import (
    OverlayCurve,
    durability_damage_figure,
    dynamic_factor_map_figure,
    mesh_parameters_figure,
    sweep_overlay_figure,
)
from service.studies import mesh_tables
from solver.errors import SolverInputError
from solver.nltv.sweep import JUMP_RATIO

#: Where the report's template lives (package data: ``web/templates/*.html``).
TEMPLATES = Path(__file__).parent / "web" / "templates"
#: Resolution of the report's and the overlay route's PNGs.
DPI = 100
#: The colour-by choice of a study whose runs vary no parameter.
RUN_INDEX = "run index"


class ReportInputError(ValueError):
    """A request the report or the overlay cannot honour; ``field`` names the input."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def study_title(study: Study) -> str:
    """What a study's plots say they show: ``study 'name'`` (or its short id when unnamed)."""
    return f"study '{study.name}'" if study.name else f"study {str(study.id)[:8]}"


def varied_parameters(study: Study, runs: Sequence[Run]) -> list[str]:
    """The parameter paths the study's runs vary: the space's own, in its order, else every
    path whose value differs between runs."""
    space = (study.spec or {}).get("space") or {}
    named = [str(k) for k in (space.get("parameters") or {})]
    if named:
        return named
    paths: dict[str, set[str]] = {}
    for run in runs:
        for k, v in (run.parameters or {}).items():
            paths.setdefault(k, set()).add(repr(v))
    return [k for k, values in paths.items() if len(values) > 1 or len(runs) == 1]


def _array(values: Sequence[Any]) -> np.ndarray:
    return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)


@dataclass
class StudyCurves:
    """Every run's curves (:class:`~service.kpis.RunCurves`) by run id, and the runs."""

    runs: list[Run]
    curves: dict[uuid.UUID, RunCurves] = field(default_factory=dict)


def study_curves(session: Session, study: Study) -> StudyCurves:
    """The stored summary rows of every run of ``study`` as curves, jumps and bands."""
    return StudyCurves(list(study.runs), kpi_curves(session, study))


def choose_color_by(study: Study, runs: Sequence[Run], color_by: str | None) -> str:
    """``color_by`` checked against the runs' parameters; default the first varied one (or
    :data:`RUN_INDEX` when the runs vary none)."""
    varied = varied_parameters(study, runs)
    if color_by is None:
        return varied[0] if varied else RUN_INDEX
    known = sorted({k for run in runs for k in (run.parameters or {})})
    if color_by == RUN_INDEX or color_by in known:
        return color_by
    raise ReportInputError("query.color_by", f"not a parameter of this study's runs: "
                                             f"{color_by!r} (they have {known or 'none'})")


def overlay_curves(curves: StudyCurves, color_by: str
                   ) -> tuple[list[OverlayCurve], list[tuple[float, float]]]:
    """The overlay's curves (one per run and direction, coloured by ``color_by``) and every
    run's hysteresis bands (Hz)."""
    out, bands = [], []
    for run in curves.runs:
        rc = curves.curves.get(run.id)
        if rc is None:
            continue
        value = run.index if color_by == RUN_INDEX else (run.parameters or {}).get(color_by)
        for direction, c in rc.curves.items():
            jumps = tuple((j.from_hz, j.to_hz, j.ratio) for j in rc.jumps
                          if j.direction == direction)
            out.append(OverlayCurve(
                run_index=run.index, value=value, direction=direction,
                mesh_frequency_hz=_array(c["mesh_frequency_hz"]), dte_rms=_array(c["dte_rms"]),
                dynamic_force_rms=_array(c["dynamic_force_rms"]),
                dynamic_factor=_array(c["dynamic_factor"]),
                max_pair_force=_array(c["max_pair_force"]), jumps=jumps))
        bands += list(rc.bands_hz)
    return out, bands


def study_overlay(session: Session, study: Study, color_by: str | None = None) -> Figure:
    """The overlay figure of ``study`` (see :func:`service.plots.sweep_overlay_figure`).

    Raises
    ------
    ReportInputError
        If ``color_by`` is not a parameter of the study's runs.
    LookupError
        If no run of the study has stored points yet.
    """
    curves = study_curves(session, study)
    chosen = choose_color_by(study, curves.runs, color_by)
    if not curves.curves:
        raise LookupError("study results")
    return _overlay_figure(study, curves, chosen)


def _overlay_figure(study: Study, curves: StudyCurves, color_by: str) -> Figure:
    lines, bands = overlay_curves(curves, color_by)
    subtitle = f"{len(curves.curves)} of {study.n_runs} runs with results, coloured by {color_by}"
    return sweep_overlay_figure(lines, color_by=color_by,
                                title=f"Sweep overlay: {study_title(study)}", subtitle=subtitle,
                                hysteresis_hz=bands)


def png_data_uri(fig: Figure) -> str:
    """``fig`` as a ``data:image/png;base64,…`` URI (:data:`DPI` dpi)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


# --------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------


@cache
def _environment() -> Environment:
    return Environment(loader=FileSystemLoader(TEMPLATES), autoescape=select_autoescape(
        enabled_extensions=("html",), default_for_string=True), keep_trailing_newline=True)


def when_utc(t: datetime | None) -> str:
    """A stored time as ``2026-12-17 23:05:04 UTC`` (every stored time is UTC); "" for none."""
    return "" if t is None else t.strftime("%Y-%m-%d %H:%M:%S UTC")


def _format(value: Any, scale: float = 1.0) -> str:
    """A table cell: numbers to 4 significant digits (after ``scale``), None as a dash."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        x = value * scale
        return f"{x:.4g}" if math.isfinite(x) else ("∞" if x > 0 else "–")
    return str(value)


#: The runs table's figures of merit: (RunKpis field, header, scale), those of the study
#: browser's table.
RUN_KPIS = tuple((name, f"{label} ({unit})" if unit else label, scale)
                 for name, label, scale, unit in KPI_COLUMNS)


def _runs_table(curves: StudyCurves, parameters: Sequence[str]) -> dict[str, Any]:
    kpis = {rid: run_kpis(rc) for rid, rc in curves.curves.items()}
    shown = [(name, header, scale) for name, header, scale in RUN_KPIS
             if any(getattr(k, name) is not None for k in kpis.values())
             and (name != "jumps" or any(k.jumps for k in kpis.values()))]
    rows = []
    for run in curves.runs:
        k = kpis.get(run.id)
        rows.append({
            "index": run.index, "state": run.state, "error": run.error,
            "parameters": [_format((run.parameters or {}).get(p)) for p in parameters],
            "points": f"{run.points_done}/{run.points_total}",
            "kpis": [_format(getattr(k, name) if k is not None else None, scale)
                     for name, _, scale in shown]})
    return {"parameters": list(parameters), "kpis": [h for _, h, _ in shown], "rows": rows}


def mesh_source(session: Session, study: Study, runs: Sequence[Run]) -> dict[str, str]:
    """The study's mesh source: ``kind``, ``model``, ``torque``, ``label`` (what its runs
    used) and, for LTCA sources, ``ltca`` (the dataset or the built-in LTCA)."""
    mesh = (study.spec or {}).get("mesh") or {}
    out = {"kind": str(mesh.get("kind", "–")), "model": str(mesh.get("model", "multi")),
           "torque": _format(mesh.get("torque"), 1.0) if mesh.get("torque") is not None
           else "design operating torque"}
    labels = sorted({str(r.summary["source"]) for r in runs
                     if r.summary and r.summary.get("source")})
    out["label"] = "; ".join(labels) if labels else "–"
    if mesh.get("kind") == "ltca" and mesh.get("ltca_dataset_id"):
        dataset = session.get(LtcaDataset, uuid.UUID(str(mesh["ltca_dataset_id"])))
        if dataset is not None:
            tool = " ".join(x for x in (dataset.source_tool, dataset.source_version) if x)
            tool = tool or "tool not given"
            out["ltca"] = (f"dataset {dataset.id} ({dataset.file_format}, {tool}, "
                           f"sha256 {dataset.content_hash[:16]}…)")
    elif mesh.get("kind") == "builtin":
        out["ltca"] = "built-in LTCA (solver/ltca/builtin.py) from the design's blank geometry"
    return out


def _mesh_figure(session: Session, study: Study, design: Design) -> tuple[str | None, str]:
    """The base design's mesh parameters (single- and multi-point) as a data URI, or None and
    why not."""
    try:
        single, multi = mesh_tables(session, study)
    except (SolverInputError, ValueError) as exc:  # StudySpecError: the source has no table
        return None, str(exc)
    fig = mesh_parameters_figure(single, multi, title=f"Mesh parameters: {study_title(study)}, "
                                                      f"design '{design.name}' (base)")
    return png_data_uri(fig), ""


def _durability(session: Session, study: Study) -> dict[str, Any] | None:
    """The newest succeeded study-scope durability analysis of ``study``, for the report."""
    analysis = session.scalars(
        select(DurabilityAnalysis).where(DurabilityAnalysis.study_id == study.id,
                                         DurabilityAnalysis.scope == "study",
                                         DurabilityAnalysis.state == AnalysisState.succeeded)
        .order_by(DurabilityAnalysis.created.desc(), DurabilityAnalysis.id).limit(1)
    ).one_or_none()
    if analysis is None or analysis.summary is None:
        return None
    summary, provenance = analysis.summary, analysis.provenance or {}
    miner = summary["miner_variants"][-1]
    material = (provenance.get("material", {}).get(miner, {}).get("name", "material"))
    every = list(session.scalars(select(DurabilityDamage).where(
        DurabilityDamage.analysis_id == analysis.id)))
    rows = [r for r in every if r.miner == miner]
    title = f"Durability: {study_title(study)}"
    damage_png = png_data_uri(durability_damage_figure(
        damage_series(rows, miner), block_duration_s=summary["block_duration_s"],
        material=f"{material}, Miner {miner}", title=title))
    kv_png = png_data_uri(dynamic_factor_map_figure(stored_dynamic_factor_map(summary),
                                                    title=f"K_v map: {study_title(study)}"))
    return {
        "id": str(analysis.id), "created": when_utc(analysis.created), "miner": miner,
        "material": material, "solver_version": provenance.get("solver_version", "–"),
        "block_h": _format(summary["block_duration_s"] / 3600.0),
        "required_life_h": _format(summary.get("required_life_h")),
        "points": summary.get("points"), "counting": provenance.get("counting", "–"),
        **_worst_teeth(every),
        "damage_png": damage_png, "kv_png": kv_png}


def _worst_teeth(rows: Sequence[DurabilityDamage]) -> dict[str, Any]:
    """The damage table of the report: the worst tooth of each Miner variant, member, flank
    and failure mode (:func:`~service.durability.results.worst_teeth`), largest damage first;
    groups never loaded (no damage on any tooth) listed by name only."""
    worst = [w for w in worst_teeth(rows) if w.damage_per_block > 0.0]
    unloaded = {f"{w.member} {w.flank} {w.mode}" for w in worst_teeth(rows)
                if w.damage_per_block <= 0.0}
    return {"worst": [{"miner": w.miner, "member": w.member, "flank": w.flank,
                       "mode": w.mode, "tooth": w.tooth, "damage": _format(w.damage_per_block),
                       "life_h": _format(math.inf if w.life_h is None else w.life_h),
                       "safety_factor": _format(math.inf if w.safety_factor is None
                                                else w.safety_factor),
                       "max_stress_mpa": _format(w.max_stress_pa, 1e-6),
                       "static_ok": _format(w.static_ok), "teeth": w.teeth}
                      for w in sorted(worst, key=lambda w: -w.damage_per_block)],
            "unloaded": sorted(unloaded)}


def _spec_rows(spec: Mapping[str, Any]) -> list[tuple[str, str]]:
    analysis = spec.get("analysis") or {}
    sweep = analysis.get("sweep") or {}
    space = spec.get("space") or {}
    rows = [("analysis", str(analysis.get("kind", "–")))]
    if sweep:
        rows.append(("sweep", f"{_format(sweep.get('start_hz'))}–{_format(sweep.get('stop_hz'))}"
                              f" Hz mesh frequency, {sweep.get('n')} points, "
                              f"{sweep.get('mode', 'independent')}"
                              + (f" ({sweep.get('direction', 'both')})"
                                 if sweep.get("mode") == "continuation" else "")))
    if "record_cycles" in analysis:
        rows.append(("recorded cycles", str(analysis["record_cycles"])))
    rows.append(("parameter space", str(space.get("kind", "single run"))))
    for path, values in (space.get("parameters") or {}).items():
        text = (", ".join(_format(v) for v in values) if isinstance(values, list) else
                f"{_format(values.get('low'))} … {_format(values.get('high'))}"
                if isinstance(values, dict) else str(values))
        rows.append((f"  {path}", text))
    return rows


def _jump_rows(curves: StudyCurves) -> list[dict[str, Any]]:
    """One row per run and sweep direction with jumps: their count, the largest (by the
    DTE RMS ratio, either way) and every landing frequency (Hz)."""
    rows = []
    for run in curves.runs:
        rc = curves.curves.get(run.id)
        for direction in (rc.curves if rc is not None else {}):
            found = [j for j in rc.jumps if j.direction == direction] if rc else []
            if not found:
                continue
            big = max(found, key=lambda j: abs(math.log(j.ratio)) if j.ratio > 0 else 0.0)
            rows.append({"run": run.index, "direction": direction, "count": len(found),
                         "largest": f"{big.from_hz:.0f} → {big.to_hz:.0f} Hz, DTE RMS "
                                    f"×{big.ratio:.3g}",
                         "at": ", ".join(f"{j.to_hz:.0f}" for j in found)})
    return rows


def render_study_report(session: Session, study: Study) -> str:
    """The self-contained HTML report of ``study`` (see the module docstring)."""
    design = session.get_one(Design, study.design_id)
    curves = study_curves(session, study)
    parameters = varied_parameters(study, curves.runs)
    overlay = None
    if curves.curves:
        chosen = choose_color_by(study, curves.runs, None)
        overlay = png_data_uri(_overlay_figure(study, curves, chosen))
    jumps = _jump_rows(curves)
    mesh_png, mesh_note = _mesh_figure(session, study, design)
    context = {
        "title": f"hypodyn report: {study_title(study)}",
        "study": {"id": str(study.id), "name": study.name or "(unnamed)", "state": study.state,
                  "created": when_utc(study.created), "finished": when_utc(study.finished),
                  "n_runs": study.n_runs},
        "design": {"id": str(design.id), "name": design.name, "hash": design.content_hash},
        "solver_version": hypodyn_version(),
        "generated": when_utc(datetime.now(UTC)),
        "mesh": mesh_source(session, study, curves.runs),
        "spec": _spec_rows(study.spec or {}),
        "mesh_png": mesh_png, "mesh_note": mesh_note,
        "overlay_png": overlay, "jumps": jumps,
        "jump_ratio": f"{JUMP_RATIO:g}",
        "analysis_kind": ((study.spec or {}).get("analysis") or {}).get("kind"),
        "runs": _runs_table(curves, parameters),
        "durability": _durability(session, study),
    }
    return _environment().get_template("report.html").render(**context)
