"""A study's KPI table: one row per run with its parameters and stored figures of merit
(``run_kpis``), filtered on KPIs and parameters (``run_parameters``) in SQL, sorted; as JSON
pages, CSV or Parquet."""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from typing import Annotated, Any, Literal

from fastapi import Query, Request, Response
from fastapi.routing import APIRouter
from sqlalchemy.orm import Session

from service.api.caching import json_rows
from service.api.deps import CurrentProject, Limit, Offset, SessionDep, SettingsDep
from service.api.errors import problem, unprocessable
from service.api.routes.results import MAX_FILTERS, _download, _study_or_404
from service.db.models import Design, Project, Study
from service.export import encode, provenance
from service.kpis import (
    KpiFilter,
    backfill_study_kpis,
    kpi_column,
    kpi_table,
    study_kpi_rows,
    study_parameter_paths,
)
from service.schemas.common import FILTER_MAX, Page, QueryFilter, QueryName
from service.schemas.kpis import RunKpiRead
from service.settings import Settings
from solver.vocabulary import ExportFormat

router = APIRouter(tags=["results"])

_FILTER_HELP = ("`column op value` on a KPI column (SI units), `index`, `state`, "
                "`contact_loss` (true/false) or `param.<field path>`; op one of > >= < <= = !=; "
                "repeat for AND, e.g. max_dte_rms>2e-6 or param.operating.pinion_torque>=100")
KpiFilters = Annotated[list[QueryFilter] | None, Query(
    max_length=MAX_FILTERS, description=f"{_FILTER_HELP} (at most {MAX_FILTERS}, each at most "
                                        f"{FILTER_MAX} characters)")]
Sort = Annotated[QueryName, Query(description="column to sort on: `index`, `state`, a KPI "
                                              "column or `param.<field path>`; missing "
                                              "values last")]
Order = Annotated[Literal["asc", "desc"], Query(description="sort order")]


def _parsed(study: Study, texts: Sequence[str], sort: str) -> list[KpiFilter]:
    """Every filter and the sort column checked; one 422 listing all bad ones."""
    paths = study_parameter_paths(study)
    parsed, problems = [], []
    for text in texts:
        try:
            parsed.append(KpiFilter.parse(text, paths))
        except ValueError as exc:
            problems.append(problem("query.filter", str(exc)))
    try:
        kpi_column(sort, paths)
    except ValueError as exc:
        problems.append(problem("query.sort", str(exc)))
    if problems:
        raise unprocessable(problems)
    return parsed


def _rows(session: Session, settings: Settings, project: Project, study_id: uuid.UUID,
          texts: Sequence[str], sort: str, order: str, limit: int = 2**31 - 1,
          offset: int = 0) -> tuple[Study, list[dict[str, Any]], int]:
    study = _study_or_404(session, project, study_id)
    filters = _parsed(study, texts, sort)
    backfill_study_kpis(settings, session, study)
    rows, count = study_kpi_rows(session, study, filters=filters, sort=sort, order=order,
                                 limit=limit, offset=offset)
    return study, rows, count


@router.get("/studies/{study_id}/kpis", summary="A study's runs with their figures of merit",
            response_model=Page[RunKpiRead], response_model_exclude_unset=True)
def study_kpis(study_id: uuid.UUID, request: Request, session: SessionDep,
               settings: SettingsDep, project: CurrentProject, filter: KpiFilters = None,
               sort: Sort = "index", order: Order = "asc", limit: Limit = 1000,
               offset: Offset = 0) -> Response:
    """One row per run: id, index, state, ``reused_from``, each parameter as
    ``param.<path>``, the stored KPIs (null for runs that have not succeeded); only the runs
    matching every ``filter``. Runs that succeeded before KPIs were stored get them on this
    first read. With an ETag (``If-None-Match`` answers 304 while the page is unchanged)."""
    _, rows, count = _rows(session, settings, project, study_id, filter or [], sort, order,
                           limit, offset)
    return json_rows(request, {"data": rows, "count": count})


def _export(session: Session, settings: Settings, project: Project,
            study_id: uuid.UUID, texts: Sequence[str], sort: str, order: str,
            fmt: ExportFormat) -> Response:
    study, rows, _ = _rows(session, settings, project, study_id, texts, sort, order)
    table = kpi_table(rows, study_parameter_paths(study),
                      provenance(study, session.get_one(Design, study.design_id)))
    return _download(encode(table, fmt), fmt, f"study-{study.id}-kpis.{fmt}")


_EXPORT = {"content": {"application/vnd.apache.parquet": {}, "text/csv": {}},
           "description": "one row per run: parameters and KPIs (units and provenance in the "
                          "Parquet schema metadata under hypodyn.* keys)"}


@router.get("/studies/{study_id}/kpis.csv", response_class=Response, responses={200: _EXPORT},
            summary="A study's KPI table as CSV")
def study_kpis_csv(study_id: uuid.UUID, session: SessionDep, settings: SettingsDep,
                   project: CurrentProject, filter: KpiFilters = None, sort: Sort = "index",
                   order: Order = "asc") -> Response:
    return _export(session, settings, project, study_id, filter or [], sort, order, "csv")


@router.get("/studies/{study_id}/kpis.parquet", response_class=Response,
            responses={200: _EXPORT}, summary="A study's KPI table as Parquet")
def study_kpis_parquet(study_id: uuid.UUID, session: SessionDep, settings: SettingsDep,
                       project: CurrentProject, filter: KpiFilters = None,
                       sort: Sort = "index", order: Order = "asc") -> Response:
    return _export(session, settings, project, study_id, filter or [], sort, order,
                   "parquet")
