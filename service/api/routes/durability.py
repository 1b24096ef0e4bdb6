"""Durability analyses of finished runs and studies: submission (computed by a worker from the
stored per-tooth force histories), state and results: the per-tooth damage table, LDD/LRD,
the K_v map, exports (Parquet, CSV) and PNG plots.

A run must have succeeded and a study completed (409 otherwise); another project's run,
study or analysis is 404. Results of an analysis that has not succeeded are 409. The same
request for the same target finds the analysis already queued, running or succeeded (200)
instead of queueing another (service.durability.request.equivalent_analysis).
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import (
    APIRouter,
    BackgroundTasks,
    Body,
    HTTPException,
    Query,
    Request,
    Response,
    status,
)
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service import repository
from service.api import idempotent
from service.api.deps import CurrentProject, Limit, Offset, SessionDep, SettingsDep
from service.api.errors import not_found, problem, unprocessable
from service.api.idempotent import IdempotencyKey
from service.api.routes.results import PNG, png_response
from service.db.models import (
    DurabilityAnalysis,
    DurabilityDamage,
    DurabilityKv,
    Project,
    Run,
    Study,
)
from service.durability.request import (
    DurabilityConflict,
    DurabilityInputError,
    DurabilityRequest,
    canonical,
    equivalent_analysis,
)
from service.durability.results import damage_series, damage_table, stored_dynamic_factor_map
from service.durability.targets import submit_durability
from service.export import MEDIA_TYPES, encode
from service.idempotency import Replay
from service.lifecycle import AnalysisState, lock_study
from service.outbox import dispatch_pending
from service.plots import durability_damage_figure, dynamic_factor_map_figure
from service.schemas.common import Message, Page
from service.schemas.durability import (
    DamageRowRead,
    DurabilityCreated,
    DurabilityRead,
    KvMapRead,
    KvPointRead,
    LoadDistributionRead,
)
from service.schemas.examples import DURABILITY_EXAMPLES
from service.settings import Settings
from service.study_report import study_title
from solver.vocabulary import ExportFormat, Flank, Member
from solver.vocabulary import FailureMode as Mode
from solver.vocabulary import MinerVariant as Miner

router = APIRouter(tags=["durability"])

CONFLICT: dict[int | str, dict[str, Any]] = {
    409: {"model": Message, "description": "the run has not succeeded, the study has not "
          "completed, no tooth histories are stored, or the study's runs vary more than the "
          "torque"}}
NOT_READY: dict[int | str, dict[str, Any]] = {
    409: {"model": Message, "description": "the analysis has not succeeded (yet)"}}
RequestBody = Annotated[DurabilityRequest | None, Body(
    description="duty cycle, material, stress factors, required life, wear; {} or no body "
                "takes every default", openapi_examples=DURABILITY_EXAMPLES)]


def _analysis_or_404(session: Session, project: Project, analysis_id: uuid.UUID
                     ) -> DurabilityAnalysis:
    row = session.get(DurabilityAnalysis, analysis_id)
    if row is None or row.project_id != project.id:
        raise not_found("durability analysis")
    return row


def _succeeded(session: Session, project: Project, analysis_id: uuid.UUID
               ) -> DurabilityAnalysis:
    analysis = _analysis_or_404(session, project, analysis_id)
    if analysis.state != AnalysisState.succeeded or analysis.summary is None:
        failed = analysis.state in (AnalysisState.failed, AnalysisState.failed_resource)
        why = f": {analysis.error}" if analysis.error and failed else ""
        raise HTTPException(status.HTTP_409_CONFLICT,
                            detail=f"durability analysis is {analysis.state}{why}; results "
                                   "once it has succeeded")
    return analysis


#: The POSTs' responses: 200 for a replay or an equal request, 409 for a target not ready.
SUBMIT_RESPONSES: dict[int | str, dict[str, Any]] = {
    **idempotent.responses(DurabilityCreated, "the same request for the same target: the "
                                              "analysis already queued, running or succeeded"),
    **CONFLICT}
SUBMIT_RESPONSES[409] = {"model": Message, "description": (
    f"{CONFLICT[409]['description']}; or an Idempotency-Key already used for another request")}


def _location(response: Response, answer: DurabilityCreated) -> DurabilityCreated:
    response.headers["Location"] = f"/api/v1/durability/{answer.id}"
    return answer


def _submit(session: Session, settings: Settings, background: BackgroundTasks,
            request: Request, response: Response, project: Project,
            idempotency_key: str | None, body: DurabilityRequest | None,
            target: Callable[[], tuple[Study, Run | None]]) -> DurabilityCreated:
    """A replay of the request's Idempotency-Key, a new analysis of ``target()`` (its study
    and run; 202), or the equivalent one that is live or succeeded (200)."""
    wanted = body or DurabilityRequest()
    spec = canonical(wanted)
    claimed = idempotent.begin(session, request, project, idempotency_key, spec)
    if isinstance(claimed, Replay):
        return _location(response, DurabilityCreated.model_validate(
            idempotent.replayed(claimed, response)))
    study, run = target()
    study = lock_study(session, study.id) or study  # one submission per target at a time
    existing = equivalent_analysis(session, study_id=study.id,
                                   run_id=run.id if run is not None else None, spec=spec)
    if existing is not None:
        analysis, code = existing, status.HTTP_200_OK
    else:
        try:
            analysis = submit_durability(session, study=study, run=run, request=wanted)
        except DurabilityConflict as exc:
            raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
        except DurabilityInputError as exc:
            raise unprocessable([problem(exc.loc, exc.msg)]) from None
        code = status.HTTP_202_ACCEPTED
    answer = DurabilityCreated.model_validate(analysis)
    idempotent.record(claimed, code, answer)
    session.commit()
    if existing is None:
        background.add_task(dispatch_pending, settings)
    response.status_code = code
    return _location(response, answer)


@router.post("/runs/{run_id}/durability", status_code=status.HTTP_202_ACCEPTED,
             summary="Queue a durability analysis of a succeeded run",
             responses=SUBMIT_RESPONSES)
def create_run_durability(run_id: uuid.UUID, request: Request, session: SessionDep,
                          settings: SettingsDep, project: CurrentProject,
                          background: BackgroundTasks, response: Response,
                          body: RequestBody = None, idempotency_key: IdempotencyKey = None
                          ) -> DurabilityCreated:
    """Damage, life and safety factors per tooth and flank (bending and pitting, each Miner
    variant), equivalent torque, K_v per point, LDD/LRD, from the run's tooth histories; a
    worker computes it (poll ``GET /durability/{id}``). The same request for the run again
    answers 200 with the analysis queued, running or succeeded."""
    def target() -> tuple[Study, Run | None]:
        run = repository.get_run(session=session, project_id=project.id, run_id=run_id)
        if run is None:
            raise not_found("run")
        return session.get_one(Study, run.study_id), run

    return _submit(session, settings, background, request, response, project,
                   idempotency_key, body, target)


@router.post("/studies/{study_id}/durability", status_code=status.HTTP_202_ACCEPTED,
             summary="Queue a durability analysis over every run of a completed study",
             responses=SUBMIT_RESPONSES)
def create_study_durability(study_id: uuid.UUID, request: Request, session: SessionDep,
                            settings: SettingsDep, project: CurrentProject,
                            background: BackgroundTasks, response: Response,
                            body: RequestBody = None, idempotency_key: IdempotencyKey = None
                            ) -> DurabilityCreated:
    """One duty cycle over the simulated points of all runs (one design at several torques:
    the runs may vary ``operating.pinion_torque`` only); the K_v map spans the study's
    torque × speed points. The same request for the study again answers 200 with the
    analysis queued, running or succeeded."""
    def target() -> tuple[Study, Run | None]:
        study = repository.get_study(session=session, project_id=project.id,
                                     study_id=study_id)
        if study is None:
            raise not_found("study")
        return study, None

    return _submit(session, settings, background, request, response, project,
                   idempotency_key, body, target)


@router.get("/studies/{study_id}/durability", summary="List a study's durability analyses")
def list_durability(study_id: uuid.UUID, session: SessionDep, project: CurrentProject,
                    limit: Limit = 100, offset: Offset = 0) -> Page[DurabilityRead]:
    """Run and study analyses of the study, newest first."""
    study = repository.get_study(session=session, project_id=project.id, study_id=study_id)
    if study is None:
        raise not_found("study")
    query = select(DurabilityAnalysis).where(DurabilityAnalysis.study_id == study.id)
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(DurabilityAnalysis.created.desc(),
                                          DurabilityAnalysis.id).limit(limit).offset(offset))
    return Page[DurabilityRead](data=[DurabilityRead.model_validate(r) for r in rows],
                                count=int(count))


@router.get("/durability/{analysis_id}", summary="A durability analysis: state and results")
def get_durability(analysis_id: uuid.UUID, session: SessionDep, project: CurrentProject
                   ) -> DurabilityRead:
    return DurabilityRead.model_validate(_analysis_or_404(session, project, analysis_id))




@router.get("/durability/{analysis_id}/damage", responses=NOT_READY,
            summary="The damage table: tooth, member, flank, mode, damage, life, safety factor")
def damage(analysis_id: uuid.UUID, session: SessionDep, project: CurrentProject,
           miner: Annotated[Miner | None, Query(description="one Miner variant")] = None,
           member: Annotated[Member | None, Query(description="pinion or gear")] = None,
           flank: Annotated[Flank | None, Query(description="drive or coast")] = None,
           mode: Annotated[Mode | None, Query(description="bending or contact")] = None,
           limit: Limit = 1000, offset: Offset = 0) -> Page[DamageRowRead]:
    """One row per Miner variant, member, flank, mode and tooth, per duty block."""
    analysis = _succeeded(session, project, analysis_id)
    query = select(DurabilityDamage).where(DurabilityDamage.analysis_id == analysis.id)
    for column, value in (("miner", miner), ("member", member), ("flank", flank),
                          ("mode", mode)):
        if value is not None:
            query = query.where(getattr(DurabilityDamage, column) == value)
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(
        DurabilityDamage.miner, DurabilityDamage.member.desc(), DurabilityDamage.flank.desc(),
        DurabilityDamage.mode, DurabilityDamage.tooth).limit(limit).offset(offset))
    return Page[DamageRowRead](data=[DamageRowRead.model_validate(r) for r in rows],
                               count=int(count))


@router.get("/durability/{analysis_id}/ldd", responses=NOT_READY,
            summary="Load duration and load revolution distributions of the duty")
def load_distribution(analysis_id: uuid.UUID, session: SessionDep, project: CurrentProject
                      ) -> LoadDistributionRead:
    analysis = _succeeded(session, project, analysis_id)
    assert analysis.summary is not None
    return LoadDistributionRead.model_validate(
        {"analysis_id": analysis.id, **analysis.summary["load_distribution"]})


def _kv_points(session: Session, analysis: DurabilityAnalysis) -> list[KvPointRead]:
    rows = session.scalars(select(DurabilityKv).where(DurabilityKv.analysis_id == analysis.id)
                           .order_by(DurabilityKv.pinion_torque, DurabilityKv.pinion_speed_rpm,
                                     DurabilityKv.direction))
    return [KvPointRead.model_validate(r) for r in rows]


@router.get("/durability/{analysis_id}/kv-map", responses=NOT_READY,
            summary="K_v over the torque × speed points, with contact-loss masks")
def kv_map(analysis_id: uuid.UUID, session: SessionDep, project: CurrentProject) -> KvMapRead:
    """K_v,tooth (peak dynamic over peak quasi-static tooth force) per simulated point, and
    arranged on the torque × speed grid (the largest where several points share a cell)."""
    analysis = _succeeded(session, project, analysis_id)
    assert analysis.summary is not None
    grid = analysis.summary["dynamic_factor"]
    return KvMapRead(analysis_id=analysis.id, pinion_speed_rpm=grid["pinion_speed_rpm"],
                     pinion_torque=grid["pinion_torque"], dynamic_factor=grid["kv"],
                     simulated=grid["simulated"], contact_loss=grid["contact_loss"],
                     tooth_contact_loss=grid["tooth_contact_loss"],
                     points=_kv_points(session, analysis))


def _export(session: Session, project: Project, analysis_id: uuid.UUID, fmt: ExportFormat
            ) -> Response:
    analysis = _succeeded(session, project, analysis_id)
    rows = session.scalars(select(DurabilityDamage).where(
        DurabilityDamage.analysis_id == analysis.id).order_by(
        DurabilityDamage.miner, DurabilityDamage.member.desc(), DurabilityDamage.flank.desc(),
        DurabilityDamage.mode, DurabilityDamage.tooth))
    table, comments = damage_table(analysis, rows)
    return Response(encode(table, fmt, comments), media_type=MEDIA_TYPES[fmt],
                    headers={"Content-Disposition":
                             f'attachment; filename="durability-{analysis.id}.{fmt}"'})


_EXPORT: dict[int | str, dict[str, Any]] = {
    200: {"content": {"application/vnd.apache.parquet": {}, "text/csv": {}},
          "description": "the damage table; units and provenance in the Parquet schema "
                         "metadata (hypodyn.* keys) or in '# key: value' lines above the CSV "
                         "header"}, **NOT_READY}


@router.get("/durability/{analysis_id}/export.parquet", response_class=Response,
            responses=_EXPORT, summary="The damage table as Parquet")
def export_parquet(analysis_id: uuid.UUID, session: SessionDep, project: CurrentProject
                   ) -> Response:
    return _export(session, project, analysis_id, "parquet")


@router.get("/durability/{analysis_id}/export.csv", response_class=Response,
            responses=_EXPORT, summary="The damage table as CSV")
def export_csv(analysis_id: uuid.UUID, session: SessionDep, project: CurrentProject
               ) -> Response:
    return _export(session, project, analysis_id, "csv")


@router.get("/durability/{analysis_id}/plots/damage.png", response_class=Response,
            responses={**PNG, **NOT_READY}, summary="Damage per tooth, per member, flank, mode")
def damage_png(analysis_id: uuid.UUID, session: SessionDep, project: CurrentProject,
               miner: Annotated[Miner | None, Query(
                   description="Miner variant (default the request's last)")] = None
               ) -> Response:
    analysis = _succeeded(session, project, analysis_id)
    assert analysis.summary is not None
    variants = analysis.summary["miner_variants"]
    chosen = miner or variants[-1]
    if chosen not in variants:
        raise unprocessable([problem("query.miner", f"not computed: {chosen!r} (the analysis "
                                                    f"has {variants})")])
    rows = session.scalars(select(DurabilityDamage).where(
        DurabilityDamage.analysis_id == analysis.id, DurabilityDamage.miner == chosen))
    material = ((analysis.provenance or {}).get("material", {}).get(chosen, {})
                .get("name", "material"))
    figure = durability_damage_figure(damage_series(rows, chosen),
                                      block_duration_s=analysis.summary["block_duration_s"],
                                      material=f"{material}, Miner {chosen}",
                                      title=f"Durability: {_analysed(session, analysis)}")
    return png_response(figure)


@router.get("/durability/{analysis_id}/plots/kv-map.png", response_class=Response,
            responses={**PNG, **NOT_READY}, summary="K_v over torque × speed, contact loss marked")
def kv_map_png(analysis_id: uuid.UUID, session: SessionDep, project: CurrentProject
               ) -> Response:
    analysis = _succeeded(session, project, analysis_id)
    assert analysis.summary is not None
    return png_response(dynamic_factor_map_figure(stored_dynamic_factor_map(analysis.summary),
                                                  title=f"K_v map: {_analysed(session, analysis)}"))


def _analysed(session: Session, analysis: DurabilityAnalysis) -> str:
    """What an analysis' plots show: ``study 'name'`` or ``run 2 of study 'name'``."""
    study = session.get_one(Study, analysis.study_id)
    run = session.get(Run, analysis.run_id) if analysis.run_id is not None else None
    named = study_title(study)
    return named if run is None else f"run {run.index} of {named}"
