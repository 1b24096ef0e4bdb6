"""Results: runs, their summary tables (filterable across a study), per-tooth force histories
in slices, bulk exports (Parquet, CSV) and PNG plots."""

from __future__ import annotations

import io
import uuid
from collections.abc import Sequence
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response
from matplotlib.figure import Figure
from sqlalchemy.orm import Session

from service import repository
from service.api.caching import json_rows
from service.api.deps import MAX_INT32, CurrentProject, Limit, Offset, SessionDep
from service.api.errors import not_found, problem, unprocessable
from service.db.models import Design, Project, Run, RunPoint, Study
from service.export import MEDIA_TYPES, study_points_file, study_tooth_histories_file
from service.lifecycle import RunState
from service.plots import run_points_figure, run_subtitle, tooth_history_figure
from service.schemas.common import FILTER_MAX, Page, QueryFilter, QueryName, QueryWord
from service.schemas.results import (
    TOOTH_HISTORY_COLUMNS,
    PointFilter,
    RunPointRead,
    StudyPointRead,
    ToothHistoryEntry,
    ToothHistoryRead,
)
from service.schemas.runs import RunRead
from service.study_report import (
    ReportInputError,
    render_study_report,
    study_overlay,
    study_title,
)
from solver.vocabulary import ExportFormat

router = APIRouter()

#: Most filters one request may give.
MAX_FILTERS = 50
_FILTER_HELP = ("`column op value` on the summary table, SI units, op one of > >= < <= = !=; "
                "repeat for AND, e.g. dte_peak_to_peak>2e-6")
Filters = Annotated[list[QueryFilter] | None, Query(
    max_length=MAX_FILTERS, description=f"{_FILTER_HELP} (at most {MAX_FILTERS}, each at most "
                                        f"{FILTER_MAX} characters)")]
PNG: dict[int | str, dict[str, Any]] = {
    200: {"content": {"image/png": {}}, "description": "a PNG image"}}


def _filters(texts: Sequence[str], param: str) -> list[PointFilter]:
    """Parse every filter; one 422 listing all bad ones, each at ``query.<param>``."""
    parsed, problems = [], []
    for text in texts:
        try:
            parsed.append(PointFilter.parse(text))
        except ValueError as exc:
            problems.append(problem(f"query.{param}", str(exc)))
    if problems:
        raise unprocessable(problems)
    return parsed


def _study_or_404(session: Session, project: Project, study_id: uuid.UUID) -> Study:
    study = repository.get_study(session=session, project_id=project.id, study_id=study_id)
    if study is None:
        raise not_found("study")
    return study


def _run_or_404(session: Session, project: Project, run_id: uuid.UUID) -> Run:
    run = repository.get_run(session=session, project_id=project.id, run_id=run_id)
    if run is None:
        raise not_found("run")
    return run


def _point(p: RunPoint) -> RunPointRead:
    return RunPointRead.model_validate(p)


@router.get("/studies/{study_id}/runs", tags=["studies"], summary="List a study's runs")
def list_runs(
    study_id: uuid.UUID,
    session: SessionDep,
    project: CurrentProject,
    state: Annotated[RunState | None, Query(description="only runs in this state")] = None,
    any_point: Annotated[list[QueryFilter] | None, Query(
        max_length=MAX_FILTERS,
        description="only runs with at least one point matching all of these: " + _FILTER_HELP)
    ] = None,
    limit: Limit = 100,
    offset: Offset = 0,
) -> Page[RunRead]:
    """Runs in index order; ``any_point=dte_peak_to_peak>2e-6`` keeps the runs whose
    peak-to-peak DTE exceeds 2 µm at some operating point."""
    study = _study_or_404(session, project, study_id)
    runs, count = repository.list_runs(session=session, study=study, state=state,
                                       any_point=_filters(any_point or [], "any_point"),
                                       limit=limit, offset=offset)
    return Page[RunRead](data=[RunRead.model_validate(r) for r in runs], count=count)


@router.get("/runs/{run_id}", tags=["results"], summary="Get a run")
def get_run(run_id: uuid.UUID, session: SessionDep, project: CurrentProject) -> RunRead:
    return RunRead.model_validate(_run_or_404(session, project, run_id))


#: ``include=extra``: the summary rows with their per-interface arrays (``RunPoint.extra``).
Include = Annotated[list[Literal["extra"]] | None, Query(
    max_length=1, description="`extra`: also each row's per-interface arrays and harmonics "
                              "(left out by default: they are most of a row's bytes)")]
_CACHED: dict[int | str, dict[str, Any]] = {
    304: {"description": "unchanged since the ETag given in If-None-Match"}}


@router.get("/runs/{run_id}/points", tags=["results"], summary="A run's summary table",
            response_model=Page[RunPointRead], response_model_exclude_unset=True,
            responses=_CACHED)
def run_points(run_id: uuid.UUID, request: Request, session: SessionDep,
               project: CurrentProject, limit: Limit = 1000, offset: Offset = 0,
               include: Include = None) -> Response:
    """One row per operating point of the run's sweep, by direction then point index; with an
    ETag (``If-None-Match`` answers 304 while the page is unchanged)."""
    run = _run_or_404(session, project, run_id)
    rows, count = repository.run_point_rows(session=session, run=run, limit=limit,
                                            offset=offset, extra=bool(include))
    return json_rows(request, {"data": rows, "count": count})


@router.get("/studies/{study_id}/points", tags=["results"],
            summary="The summary tables of all runs of a study, filtered",
            response_model=Page[StudyPointRead], response_model_exclude_unset=True,
            responses=_CACHED)
def study_points(
    study_id: uuid.UUID,
    request: Request,
    session: SessionDep,
    project: CurrentProject,
    filter: Filters = None,
    limit: Limit = 1000,
    offset: Offset = 0,
    include: Include = None,
) -> Response:
    """Rows of every run, each with its run's index and parameters, that match every
    ``filter`` (e.g. ``filter=dte_peak_to_peak>2e-6&filter=mesh_frequency_hz<3000``); the
    per-interface arrays only with ``include=extra``. With an ETag: ``If-None-Match``
    answers 304 while the page is unchanged."""
    study = _study_or_404(session, project, study_id)
    rows, count = repository.study_point_rows(session=session, study=study,
                                              filters=_filters(filter or [], "filter"),
                                              limit=limit, offset=offset, extra=bool(include))
    return json_rows(request, {"data": rows, "count": count})


@router.get("/runs/{run_id}/tooth-histories", tags=["results"],
            summary="Index of a run's per-tooth force histories")
def tooth_histories(run_id: uuid.UUID, session: SessionDep, project: CurrentProject,
                    limit: Limit = 1000, offset: Offset = 0) -> Page[ToothHistoryEntry]:
    """A page of the index (``limit`` entries from ``offset``); ``count`` is the total."""
    run = _run_or_404(session, project, run_id)
    rows = repository.list_tooth_histories(session=session, run=run)
    data = [ToothHistoryEntry(direction=h.direction, point_index=h.point_index, pair=h.pair,
                              mesh_frequency_hz=h.mesh_frequency_hz, n_samples=n)
            for h, n in rows[offset:offset + limit]]
    return Page[ToothHistoryEntry](data=data, count=len(rows))


Direction = Annotated[QueryWord, Query(max_length=16, description="sweep direction of the point")]
PointIndex = Annotated[int, Query(alias="point", ge=0, le=MAX_INT32,
                                  description="operating point index")]
Pair = Annotated[int, Query(ge=-MAX_INT32, le=MAX_INT32, description="physical tooth-pair label")]


@router.get("/runs/{run_id}/tooth-history", tags=["results"],
            summary="One tooth pair's force history at one operating point of one run")
def tooth_history(run_id: uuid.UUID, session: SessionDep, project: CurrentProject,
                  point_index: PointIndex, pair: Pair, direction: Direction = "independent"
                  ) -> ToothHistoryRead:
    """The slice (run, direction, point, pair): time (s), roll angle from engagement start
    (rad), dynamic and quasi-static force (N)."""
    run = _run_or_404(session, project, run_id)
    history = repository.get_tooth_history(session=session, run=run, direction=direction,
                                           point_index=point_index, pair=pair)
    if history is None:
        raise not_found("tooth history")
    samples = repository.tooth_history_array(session=session, history=history)
    arrays = {name: samples[:, k].tolist() for k, name in enumerate(TOOTH_HISTORY_COLUMNS)}
    return ToothHistoryRead(run_id=run.id, direction=history.direction,
                            point_index=history.point_index, pair=history.pair,
                            mesh_frequency_hz=history.mesh_frequency_hz,
                            n_samples=samples.shape[0], units=TOOTH_HISTORY_COLUMNS, **arrays)


def _download(content: bytes, fmt: ExportFormat, filename: str) -> Response:
    return Response(content, media_type=MEDIA_TYPES[fmt],
                    headers={"Content-Disposition": f'attachment; filename="{filename}"'})


def _points_export(session: Session, project: Project, study_id: uuid.UUID,
                   fmt: ExportFormat) -> Response:
    study = _study_or_404(session, project, study_id)
    content, filename = study_points_file(
        study, session.get_one(Design, study.design_id),
        repository.iter_study_points(session=session, study=study), fmt)
    return _download(content, fmt, filename)


_EXPORT = {"content": {"application/vnd.apache.parquet": {}, "text/csv": {}},
           "description": "every run's points joined with the run's parameters"}


@router.get("/studies/{study_id}/export.parquet", tags=["results"], response_class=Response,
            summary="Bulk export of a study's points as Parquet", responses={200: _EXPORT})
def export_parquet(study_id: uuid.UUID, session: SessionDep, project: CurrentProject
                   ) -> Response:
    """Units and provenance (hypodyn version, study id, design hash) are in the schema
    metadata under ``hypodyn.*`` keys."""
    return _points_export(session, project, study_id, "parquet")


@router.get("/studies/{study_id}/export.csv", tags=["results"], response_class=Response,
            summary="Bulk export of a study's points as CSV", responses={200: _EXPORT})
def export_csv(study_id: uuid.UUID, session: SessionDep, project: CurrentProject) -> Response:
    return _points_export(session, project, study_id, "csv")


@router.get("/studies/{study_id}/tooth-histories.parquet", tags=["results"],
            response_class=Response, summary="Bulk export of a study's tooth histories",
            responses={200: {"content": {"application/vnd.apache.parquet": {}},
                             "description": "one row per sample, long format"}})
def export_tooth_histories(study_id: uuid.UUID, session: SessionDep, project: CurrentProject
                           ) -> Response:
    study = _study_or_404(session, project, study_id)
    content, filename = study_tooth_histories_file(
        study, session.get_one(Design, study.design_id),
        repository.iter_study_tooth_histories(session=session, study=study))
    return _download(content, "parquet", filename)


def png_response(fig: Figure) -> Response:
    """``fig`` as an image/png response (100 dpi)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return Response(buf.getvalue(), media_type="image/png")


@router.get("/runs/{run_id}/plots/frequency-response.png", tags=["results"],
            response_class=Response, responses=PNG,
            summary="DTE, dynamic force and dynamic factor against mesh frequency")
def frequency_response_png(run_id: uuid.UUID, session: SessionDep, project: CurrentProject
                           ) -> Response:
    run = _run_or_404(session, project, run_id)
    points, count = repository.list_run_points(session=session, run=run, limit=100_000,
                                               offset=0)
    if count == 0:
        raise not_found("run results")
    by_direction: dict[str, list[RunPointRead]] = {}
    for p in points:
        by_direction.setdefault(p.direction, []).append(_point(p))
    series = {d: [p.model_dump() for p in ps] for d, ps in by_direction.items()}
    return png_response(run_points_figure(series, title=f"Sweep: {study_title(run.study)}",
                                          subtitle=run_subtitle(run.index, run.parameters)))


@router.get("/runs/{run_id}/plots/tooth-history.png", tags=["results"],
            response_class=Response, responses=PNG,
            summary="One tooth pair's force over its engagement at one operating point")
def tooth_history_png(run_id: uuid.UUID, session: SessionDep, project: CurrentProject,
                      point_index: PointIndex, pair: Pair,
                      direction: Direction = "independent") -> Response:
    run = _run_or_404(session, project, run_id)
    history = repository.get_tooth_history(session=session, run=run, direction=direction,
                                           point_index=point_index, pair=pair)
    if history is None:
        raise not_found("tooth history")
    samples = repository.tooth_history_array(session=session, history=history)
    return png_response(tooth_history_figure(samples[:, 1], samples[:, 2], samples[:, 3],
                                             pair=history.pair,
                                             mesh_frequency_hz=history.mesh_frequency_hz,
                                             direction=history.direction,
                                             title=f"Tooth-pair force: {study_title(run.study)}",
                                             subtitle=run_subtitle(run.index, run.parameters)))


@router.get("/studies/{study_id}/plots/sweep-overlay.png", tags=["results"],
            response_class=Response, responses=PNG,
            summary="Every run's DTE, dynamic force, dynamic factor and tooth-pair force "
                    "against mesh frequency, overlaid")
def sweep_overlay_png(study_id: uuid.UUID, session: SessionDep, project: CurrentProject,
                      color_by: Annotated[QueryName | None, Query(
                          description="parameter path that colours the runs (default the "
                                      "first varied parameter), e.g. operating.pinion_torque, "
                                      "or `run index`")
                      ] = None) -> Response:
    """One line per run and sweep direction (up solid, down dashed), coloured by the run's
    ``color_by`` value; jumps marked, hysteresis bands shaded. 404 while no run has results;
    422 for a ``color_by`` the runs do not have."""
    study = _study_or_404(session, project, study_id)
    try:
        figure = study_overlay(session, study, color_by)
    except ReportInputError as exc:
        raise unprocessable([problem(exc.field, str(exc))]) from None
    except LookupError:
        raise not_found("study results") from None
    return png_response(figure)


@router.get("/studies/{study_id}/report.html", tags=["results"], response_class=Response,
            summary="A self-contained HTML report of a study for a design review",
            responses={200: {"content": {"text/html": {}},
                             "description": "one HTML file, images inlined, no external "
                                            "reference"}})
def study_report_html(study_id: uuid.UUID, session: SessionDep, project: CurrentProject
                      ) -> Response:
    """Provenance (design hash, solver version, mesh and LTCA source), the mesh parameters,
    the sweep overlays with jumps, the runs and their figures of merit, and the K_v map and
    damage table of the newest succeeded durability analysis of the study."""
    study = _study_or_404(session, project, study_id)
    html = render_study_report(session, study)
    return Response(html, media_type="text/html; charset=utf-8", headers={
        "Content-Disposition": f'attachment; filename="{report_filename(study)}"'})


def report_filename(study: Study) -> str:
    """``hypodyn-study-<first 8 hex digits of the id>.html``."""
    return f"hypodyn-study-{str(study.id)[:8]}.html"
