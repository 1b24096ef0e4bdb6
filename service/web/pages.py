"""What each page of the study browser shows, read from the database: plain data for the
templates and for the plots (JSON-ready: finite floats or None, strings, lists).

Every reader takes the signed-in project and answers None for another project's study or run,
so the routes answer 404 exactly as the API does.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from service import repository
from service.db.models import (
    Design,
    DurabilityAnalysis,
    DurabilityDamage,
    Project,
    Run,
    RunKpi,
    Study,
)
from service.durability.results import WorstTooth, worst_teeth
from service.export import hypodyn_version
from service.kpis import (
    DURABILITY_KPI_COLUMNS,
    DURABILITY_KPIS,
    KPI_COLUMNS,
    RunCurves,
    RunKpis,
    is_continuation,
    kpis_of_row,
    run_curves,
    run_kpis,
    study_curves,
)
from service.lifecycle import StudyState, study_progress
from service.study_report import mesh_source, varied_parameters, when_utc

#: Study states that will not change any more.
TERMINAL_STUDY_STATES = frozenset({StudyState.completed.value, StudyState.failed.value,
                                   StudyState.cancelled.value})
#: Most rows of a damage table a page shows (the worst first); the export has all.
DAMAGE_ROWS_SHOWN = 24
#: Most runs one comparison takes.
MAX_COMPARED = 20


@dataclass(frozen=True)
class RunRow:
    """One run in a table: identity, state, its parameter values and figures of merit
    (stored ones where the run has them, else computed from its points so far) with the
    durability KPIs of the newest analysis covering it (:data:`DURABILITY_KPIS`, None
    without one)."""

    id: uuid.UUID
    study_id: uuid.UUID
    index: int
    state: str
    parameters: dict[str, Any]
    points_done: int
    points_total: int
    error: str
    kpis: RunKpis
    curves: RunCurves
    durability: dict[str, float | None] = field(
        default_factory=lambda: dict.fromkeys(DURABILITY_KPIS))

    def kpi(self, name: str) -> Any:
        """The value of KPI column ``name`` (a :data:`KPI_COLUMNS` or durability one)."""
        return self.durability[name] if name in self.durability else getattr(self.kpis, name)

    def plot_json(self, label: str = "") -> dict[str, Any]:
        """The run as the overlay plots read it (``hypodyn.js``)."""
        return {"id": str(self.id), "index": self.index, "state": self.state,
                "label": label or f"run {self.index}", "parameters": self.parameters,
                **self.curves.as_json()}


@dataclass(frozen=True)
class StudyPage:
    study: Study
    design: Design
    progress: dict[str, int]
    runs: list[RunRow]
    varied: list[str]
    spec_sections: dict[str, Any]
    provenance: dict[str, str]
    analyses: list[AnalysisView] = field(default_factory=list)

    @property
    def terminal(self) -> bool:
        return self.study.state in TERMINAL_STUDY_STATES

    @property
    def kpi_columns(self) -> tuple[tuple[str, str, float, str], ...]:
        """The runs table's KPI columns: :data:`KPI_COLUMNS`, and the durability ones when
        some run has them."""
        if any(v is not None for r in self.runs for v in r.durability.values()):
            return (*KPI_COLUMNS, *DURABILITY_KPI_COLUMNS)
        return KPI_COLUMNS


@dataclass(frozen=True)
class AnalysisView:
    """A durability analysis as a page shows it: state, worst teeth, the top of its damage
    table and the K_v grid."""

    analysis: DurabilityAnalysis
    worst: list[WorstTooth]
    damage: list[DurabilityDamage]
    damage_count: int
    kv: dict[str, Any] | None


def study_rows(session: Session, project: Project, *, limit: int, offset: int
               ) -> tuple[list[tuple[Study, dict[str, int]]], int]:
    """A page of the project's studies, newest first, each with its progress; and the count."""
    studies, count = repository.list_studies(session=session, project_id=project.id,
                                             limit=limit, offset=offset)
    return [(s, study_progress(session, s)) for s in studies], count


def progress_of(session: Session, project: Project, ids: Iterable[uuid.UUID]
                ) -> dict[str, dict[str, Any]]:
    """State and progress of each of the project's studies among ``ids`` (others left out)."""
    out: dict[str, dict[str, Any]] = {}
    for study_id in ids:
        study = repository.get_study(session=session, project_id=project.id, study_id=study_id)
        if study is not None:
            out[str(study.id)] = {"state": study.state, "progress": study_progress(session, study),
                                  "terminal": study.state in TERMINAL_STUDY_STATES}
    return out


def _run_rows(session: Session, study: Study, runs: Sequence[Run]) -> list[RunRow]:
    """Rows with curves and KPIs of ``runs`` (of ``study``), reading the points once: the
    stored KPIs (``run_kpis``) where a run has them, computed from the curves otherwise (runs
    still running, or from before KPIs were stored)."""
    curves = study_curves(session, study)
    stored = {k.run_id: k for k in session.scalars(
        select(RunKpi).where(RunKpi.study_id == study.id))}
    empty = RunCurves(curves={})
    rows = []
    for run in runs:
        rc = curves.get(run.id, empty)
        kept = stored.get(run.id)
        kpis = kpis_of_row(kept) if kept is not None else run_kpis(rc)
        durability = {k: getattr(kept, k) if kept is not None else None
                      for k in DURABILITY_KPIS}
        rows.append(RunRow(id=run.id, study_id=study.id, index=run.index, state=run.state,
                           parameters=dict(run.parameters), points_done=run.points_done,
                           points_total=run.points_total, error=run.error,
                           kpis=kpis, curves=rc, durability=durability))
    return rows


def mesh_source_label(session: Session, study: Study) -> str:
    """The study's mesh source in words: what its runs used, and the LTCA behind it."""
    source = mesh_source(session, study, study.runs)
    used = source["label"] if source["label"] != "–" else f"{source['kind']}, {source['model']}"
    return f"{used}; {source['ltca']}" if source.get("ltca") else used


def study_page(session: Session, project: Project, study_id: uuid.UUID) -> StudyPage | None:
    """Everything the study page shows, or None (unknown or another project's)."""
    study = repository.get_study(session=session, project_id=project.id, study_id=study_id)
    if study is None:
        return None
    design = session.get_one(Design, study.design_id)
    runs = _run_rows(session, study, study.runs)
    spec = dict(study.spec)
    sections = {"mesh source": mesh_source_label(session, study),
                "analysis": spec.get("analysis"), "parameter space": spec.get("space")}
    provenance = {"study id": str(study.id), "design": f"{design.name} ({design.id})",
                  "design hash (sha256)": design.content_hash,
                  "solver version": hypodyn_version(),
                  "submitted": when_utc(study.created),
                  "finished": when_utc(study.finished) or "—",
                  "idempotency key": study.idempotency_key or "—",
                  "derived from": str(study.parent_id) if study.parent_id else "—",
                  "runs reused (copied from equal runs)": _reused_label(study.runs)}
    return StudyPage(study=study, design=design, progress=study_progress(session, study),
                     runs=runs, varied=varied_parameters(study, study.runs),
                     spec_sections=sections,
                     provenance=provenance, analyses=analyses_of(session, study))


def _reused_label(runs: list[Run]) -> str:
    """How many runs copied another's results (``service.reuse``), with their sources."""
    reused = [(run.index, run.reused_from) for run in runs if run.reused_from is not None
              and run.state == "succeeded"]
    if not reused:
        return "none"
    shown = ", ".join(f"run {i} ← {source}" for i, source in reused[:5])
    more = f", … ({len(reused) - 5} more)" if len(reused) > 5 else ""
    return f"{len(reused)} of {len(runs)}: {shown}{more}"


def analyses_of(session: Session, study: Study, run: Run | None = None) -> list[AnalysisView]:
    """The study's durability analyses (only the run's own and the study-level ones when
    ``run`` is given), newest first."""
    query = select(DurabilityAnalysis).where(DurabilityAnalysis.study_id == study.id)
    if run is not None:
        query = query.where((DurabilityAnalysis.run_id == run.id)
                            | DurabilityAnalysis.run_id.is_(None))
    views = []
    for analysis in session.scalars(query.order_by(DurabilityAnalysis.created.desc())):
        rows = list(session.scalars(select(DurabilityDamage).where(
            DurabilityDamage.analysis_id == analysis.id)))
        damage = sorted(rows, key=lambda r: (-r.damage_per_block, r.tooth))
        views.append(AnalysisView(analysis=analysis, worst=worst_teeth(rows),
                                  damage=damage[:DAMAGE_ROWS_SHOWN], damage_count=len(rows),
                                  kv=(analysis.summary or {}).get("dynamic_factor")))
    return views


@dataclass(frozen=True)
class RunPage:
    study: Study
    design: Design
    run: RunRow
    summary: dict[str, Any] | None
    histories: list[dict[str, Any]]
    analyses: list[AnalysisView]

    @property
    def mesh_table(self) -> bool:
        """Whether the run's mesh source has roll-angle tables to show (not a constant mesh)."""
        return (self.study.spec.get("mesh") or {}).get("kind") in ("builtin", "ltca")


def run_page(session: Session, project: Project, run_id: uuid.UUID) -> RunPage | None:
    """Everything the run page shows, or None (unknown or another project's)."""
    run = repository.get_run(session=session, project_id=project.id, run_id=run_id)
    if run is None:
        return None
    study = run.study
    design = session.get_one(Design, study.design_id)
    rows, _ = repository.run_point_rows(session=session, run=run, limit=2**31 - 1, offset=0,
                                        extra=False)
    curves = run_curves(rows, continuation=is_continuation(study.spec or {}))
    row = RunRow(id=run.id, study_id=study.id, index=run.index, state=run.state,
                 parameters=dict(run.parameters), points_done=run.points_done,
                 points_total=run.points_total, error=run.error, kpis=run_kpis(curves),
                 curves=curves)
    histories = [{"direction": h.direction, "point": h.point_index, "pair": h.pair,
                  "mesh_frequency_hz": h.mesh_frequency_hz, "n_samples": n}
                 for h, n in repository.list_tooth_histories(session=session, run=run)]
    return RunPage(study=study, design=design, run=row, summary=run.summary,
                   histories=histories, analyses=analyses_of(session, study, run))


def tooth_history(session: Session, project: Project, run_id: uuid.UUID, direction: str,
                  point: int, pair: int) -> dict[str, Any] | None:
    """One stored tooth-pair force history (roll angle from engagement start in rad, forces
    in N, time in s), or None."""
    run = repository.get_run(session=session, project_id=project.id, run_id=run_id)
    if run is None:
        return None
    history = repository.get_tooth_history(session=session, run=run, direction=direction,
                                           point_index=point, pair=pair)
    if history is None:
        return None
    samples = repository.tooth_history_array(session=session, history=history)
    return {"direction": direction, "point": point, "pair": pair,
            "mesh_frequency_hz": history.mesh_frequency_hz,
            "time_s": samples[:, 0].tolist(), "roll_angle_rad": samples[:, 1].tolist(),
            "force_n": samples[:, 2].tolist(), "quasi_static_force_n": samples[:, 3].tolist()}


# --------------------------------------------------------------------------------------------
# Comparison
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Comparison:
    """Side-by-side columns (one per run or study) of labelled rows, each row flagged when its
    values differ, and the runs whose curves are overlaid (each labelled)."""

    kind: str                                   # runs | studies
    columns: list[dict[str, Any]]               # label, link
    rows: list[tuple[str, list[str], bool]]     # name, values, differs
    runs: list[tuple[RunRow, str, str]]         # run, label, group (study name)
    missing: list[str]


def _text(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = value


def _rows(names: Sequence[str], values: Sequence[Mapping[str, Any]]
          ) -> list[tuple[str, list[str], bool]]:
    rows = []
    for name in names:
        texts = [_text(v.get(name)) for v in values]
        rows.append((name, texts, len(set(texts)) > 1))
    return rows


def _kpi_values(kpis: RunKpis) -> dict[str, Any]:
    out = {}
    for name, label, scale, unit in KPI_COLUMNS:
        value = getattr(kpis, name)
        if isinstance(value, float) and not isinstance(value, bool):
            value = value * scale
        out[f"{label} ({unit})" if unit else label] = value
    return out


def compare_runs(session: Session, project: Project, run_ids: Sequence[uuid.UUID]
                 ) -> Comparison:
    """Runs side by side: study, state, every parameter, the KPIs; curves overlaid."""
    found: list[tuple[RunRow, Study]] = []
    missing = []
    for run_id in run_ids[:MAX_COMPARED]:
        run = repository.get_run(session=session, project_id=project.id, run_id=run_id)
        if run is None:
            missing.append(str(run_id))
            continue
        found.append((_run_rows(session, run.study, [run])[0], run.study))
    names: list[str] = ["study", "state", "points"]
    values: list[dict[str, Any]] = []
    for row, study in found:
        v: dict[str, Any] = {"study": study.name or str(study.id)[:8], "state": row.state,
                             "points": f"{row.points_done}/{row.points_total}"}
        for path, x in row.parameters.items():
            v[path] = x
            if path not in names:
                names.append(path)
        v.update(_kpi_values(row.kpis))
        values.append(v)
    if found:
        names += [n for n in _kpi_values(found[0][0].kpis) if n not in names]
    columns = [{"label": f"{s.name or 'study'} · run {r.index}", "href": f"/ui/runs/{r.id}"}
               for r, s in found]
    runs = [(r, f"{s.name or str(s.id)[:8]} · run {r.index}", s.name or str(s.id)[:8])
            for r, s in found]
    return Comparison(kind="runs", columns=columns, rows=_rows(names, values), runs=runs,
                      missing=missing)


def compare_studies(session: Session, project: Project, study_ids: Sequence[uuid.UUID]
                    ) -> Comparison:
    """Studies side by side: design, mesh source, analysis, parameter space (flattened
    field by field), run counts; every run's curves overlaid, grouped by study."""
    names: list[str] = []
    values: list[dict[str, Any]] = []
    columns: list[dict[str, Any]] = []
    runs: list[tuple[RunRow, str, str]] = []
    missing = []
    for study_id in study_ids[:MAX_COMPARED]:
        study = repository.get_study(session=session, project_id=project.id,
                                     study_id=study_id)
        if study is None:
            missing.append(str(study_id))
            continue
        design = session.get_one(Design, study.design_id)
        v: dict[str, Any] = {"design": design.name, "design hash": design.content_hash[:16],
                             "mesh source": mesh_source_label(session, study),
                             "state": study.state, "runs": study.n_runs}
        flat: dict[str, Any] = {}
        _flatten("", {"analysis": study.spec.get("analysis"),
                      "space": study.spec.get("space")}, flat)
        v.update(flat)
        values.append(v)
        names += [n for n in v if n not in names]
        label = study.name or str(study.id)[:8]
        columns.append({"label": label, "href": f"/ui/studies/{study.id}"})
        runs += [(r, f"{label} · run {r.index}", label)
                 for r in _run_rows(session, study, study.runs)]
    return Comparison(kind="studies", columns=columns, rows=_rows(names, values), runs=runs,
                      missing=missing)


__all__ = ["DAMAGE_ROWS_SHOWN", "MAX_COMPARED", "TERMINAL_STUDY_STATES", "AnalysisView",
           "Comparison", "RunPage", "RunRow", "StudyPage", "compare_runs",
           "compare_studies", "progress_of", "run_page", "study_page", "study_rows",
           "tooth_history"]
