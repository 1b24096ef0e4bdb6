"""Sensitivity indices of a study's KPIs (SALib over a saltelli or morris space): JSON and a
PNG bar plot."""

from __future__ import annotations

import uuid
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Response, status
from sqlalchemy.orm import Session

from service.api.deps import CurrentProject, SessionDep, SettingsDep
from service.api.errors import problem, unprocessable
from service.api.routes.results import PNG, _study_or_404, png_response
from service.db.models import Study
from service.kpis import backfill_study_kpis
from service.plots import sensitivity_figure
from service.schemas.common import QueryName
from service.schemas.sensitivity import SensitivityRead
from service.sensitivity import (
    SENSITIVITY_KPIS,
    MissingKpi,
    NotASensitivityStudy,
    Sensitivity,
    study_sensitivity,
)
from service.settings import Settings
from service.study_report import study_title

router = APIRouter(tags=["results"])

KpiQuery = Annotated[QueryName, Query(
    description="the KPI analysed, a run_kpis column: " + ", ".join(SENSITIVITY_KPIS))]
CONFLICT: dict[int | str, dict[str, Any]] = {409: {
    "description": "the study's space is not saltelli or morris, or some runs have not "
                   "succeeded or have no value of the KPI"}}


def _sensitivity(settings: Settings, session: Session, study: Study, kpi: str
                 ) -> Sensitivity:
    if kpi not in SENSITIVITY_KPIS:
        raise unprocessable([problem("query.kpi", f"unknown KPI {kpi!r}; one of: "
                                                  + ", ".join(SENSITIVITY_KPIS))])
    try:
        backfill_study_kpis(settings, session, study)  # runs from before the run_kpis table
        return study_sensitivity(session, study, kpi)
    except (NotASensitivityStudy, MissingKpi) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None


@router.get("/studies/{study_id}/sensitivity", summary="Sobol' or Morris sensitivity indices "
            "of a KPI over the study's parameters", responses=CONFLICT)
def sensitivity(study_id: uuid.UUID, session: SessionDep, settings: SettingsDep,
                project: CurrentProject, kpi: KpiQuery) -> SensitivityRead:
    """First-order and total Sobol' indices (and second-order ones when sampled) with
    bootstrap confidence half-widths for a ``saltelli`` study, Morris μ, μ*, σ and μ*'s
    confidence for a ``morris`` study, computed by SALib from every run's stored KPI (run
    index i = sample row i). 409 for another space kind, or while some runs have not
    succeeded or have no value of the KPI; 422 for an unknown KPI."""
    study = _study_or_404(session, project, study_id)
    result = _sensitivity(settings, session, study, kpi)
    return SensitivityRead.model_validate({"study_id": str(study.id), **result.as_json()})


@router.get("/studies/{study_id}/plots/sensitivity.png", response_class=Response,
            responses={**PNG, **CONFLICT},
            summary="Bar plot of a KPI's sensitivity indices per parameter")
def sensitivity_png(study_id: uuid.UUID, session: SessionDep, settings: SettingsDep,
                    project: CurrentProject, kpi: KpiQuery) -> Response:
    """S1 and ST bars with confidence whiskers (saltelli), or μ* with its confidence and σ
    (morris); the errors of ``/sensitivity``."""
    return sensitivity_png_of(settings, session, _study_or_404(session, project, study_id), kpi)


def sensitivity_png_of(settings: Settings, session: Session, study: Study, kpi: str
                       ) -> Response:
    """The bar plot of ``kpi``'s indices over ``study`` (also the study browser's); 422 or
    409 as ``/sensitivity``."""
    result = _sensitivity(settings, session, study, kpi)
    name = "Sobol' indices" if result.method == "saltelli" else "Morris elementary effects"
    return png_response(sensitivity_figure(
        result.method, result.parameters, result.per_parameter,
        title=f"{name} of {kpi}: {study_title(study)}",
        subtitle=f"{result.runs} runs, {result.conf_level:.0%} confidence"))
