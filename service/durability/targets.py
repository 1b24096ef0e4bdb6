"""What a durability analysis reads: its target runs and their simulated points.

An analysis has a *scope*: one succeeded NLTV run, or a completed study whose runs differ in
nothing but the pinion torque (one design at several torques: the K_v map spans the study's
torque × speed points and the duty cycle may visit any of them). Every simulated operating
point that has stored tooth histories becomes a :class:`PointRef` labelled
``run<index>:<direction>/<point>``, at the torque its run recorded.

The duty cycle's points are matched to simulated points here (:func:`resolve_duty`): at a
pinion speed (the simulated point of nearest speed within
:data:`~service.durability.request.SPEED_TOLERANCE`; of several, the nearest torque, then the
larger peak tooth-pair force) or by label.
"""

from __future__ import annotations

import json
import math
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from service.db import models
from service.durability.request import (
    SPEED_TOLERANCE,
    DurabilityConflict,
    DurabilityInputError,
    DurabilityRequest,
    DutyPointSpec,
    base_material,
    stress_factors,
)
from service.lifecycle import AnalysisScope, AnalysisState, RunState, StudyState
from service.outbox import enqueue_durability
from service.studies import variant_of
from service.study_spec import StudySpec, StudySpecError
from solver.design import Design, parse_design
from solver.durability import pair_class_order

#: The one design field a study analysis lets its runs vary.
TORQUE_PATH = "operating.pinion_torque"


@dataclass(frozen=True)
class PointRef:
    """A simulated operating point with stored tooth histories (without the histories).

    Attributes
    ----------
    label : str
        ``run<index>:<direction>/<point>``.
    pinion_speed_rpm : float, rpm
        60 f_m / z_p.
    pinion_torque : float, N·m
        The run's torque.
    history_ids, pairs : tuple
        The ToothHistory rows, in pair-class order (one per distinct history).
    max_pair_force : float, N
        The point summary's largest tooth-pair force (0 if unknown).
    """

    label: str
    run_id: uuid.UUID
    run_index: int
    direction: str
    point_index: int
    mesh_frequency_hz: float
    pinion_speed_rpm: float
    pinion_torque: float
    regime: str | None
    separation_fraction: float
    max_pair_force: float
    history_ids: tuple[uuid.UUID, ...]
    pairs: tuple[int, ...]

    def provenance(self) -> dict[str, Any]:
        return {"label": self.label, "run_id": str(self.run_id), "run_index": self.run_index,
                "direction": self.direction, "point_index": self.point_index,
                "mesh_frequency_hz": self.mesh_frequency_hz,
                "pinion_speed_rpm": self.pinion_speed_rpm, "pinion_torque": self.pinion_torque,
                "regime": self.regime, "pairs": list(self.pairs),
                "tooth_history_ids": [str(h) for h in self.history_ids]}


def point_label(run_index: int, direction: str, point_index: int) -> str:
    return f"run{run_index}:{direction}/{point_index}"


def recorded_torque(run: models.Run) -> float:
    """The pinion torque ``run`` was simulated at, N·m, as the run recorded it.

    Raises
    ------
    DurabilityConflict
        If the run recorded no torque (only succeeded NLTV runs record one).
    """
    torque = (run.summary or {}).get("pinion_torque")
    if isinstance(torque, int | float) and not isinstance(torque, bool) and torque > 0:
        return float(torque)
    raise DurabilityConflict(f"run {run.index} recorded no pinion torque")


def _design_of(base: Design, run: models.Run) -> Design:
    """The design ``run`` was computed for; DurabilityConflict if it is no longer valid (a
    rule of the design model changed since the run was submitted)."""
    try:
        return variant_of(base, run.parameters, run_index=run.index)
    except StudySpecError as exc:
        raise DurabilityConflict(f"run {run.index}: its design variant is not valid any more: "
                                 f"{exc.msg}") from None


@dataclass(frozen=True, eq=False)
class Target:
    """What an analysis reads: the study (and its parsed spec), the runs and their design."""

    study: models.Study
    spec: StudySpec
    runs: list[models.Run]
    design: Design
    scope: AnalysisScope


def analysis_target(session: Session, study: models.Study, run: models.Run | None) -> Target:
    """The runs an analysis of ``run`` (or of the whole ``study``) reads, and their design.

    Raises
    ------
    DurabilityConflict
        If the run has not succeeded, the study has not completed, the study is not an NLTV
        study, or the study's runs vary another design field than the pinion torque.
    """
    try:
        spec = StudySpec.model_validate(study.spec)
    except ValidationError:
        raise DurabilityConflict("the study's specification cannot be read") from None
    if spec.analysis.kind != "nltv":
        raise DurabilityConflict(f"durability needs per-tooth force histories of an NLTV "
                                 f"study, not of a {spec.analysis.kind!r} study")
    base = parse_design(session.get_one(models.Design, study.design_id).body)
    if run is not None:
        if run.state != RunState.succeeded:
            raise DurabilityConflict(f"run is {run.state}: durability needs a succeeded run")
        return Target(study, spec, [run], _design_of(base, run), "run")
    if study.state != StudyState.completed:
        raise DurabilityConflict(f"study is {study.state}: a study analysis needs every run "
                                 "succeeded (analyse single runs with /runs/{id}/durability)")
    runs = list(session.scalars(select(models.Run).where(models.Run.study_id == study.id)
                                .order_by(models.Run.index)))
    paths = sorted({p for r in runs for p in r.parameters} - {TORQUE_PATH})
    varied = [p for p in paths
              if len({json.dumps(r.parameters.get(p)) for r in runs}) > 1]
    if varied:
        raise DurabilityConflict(
            f"the study's runs vary {', '.join(varied)} besides the torque: a study analysis "
            "combines the runs of one design at several torques; analyse each run instead "
            "(/runs/{id}/durability)")
    return Target(study, spec, runs, _design_of(base, runs[0]), "study")


def point_refs(session: Session, target: Target) -> list[PointRef]:
    """The simulated points of the target's runs that have tooth histories, in run, direction
    and point order. Raises :class:`DurabilityConflict` if there are none."""
    runs, design = target.runs, target.design
    by_id = {r.id: r for r in runs}

    def of_runs(column: Any) -> Any:
        if target.scope == "run":
            return column == runs[0].id
        return column.in_(select(models.Run.id).where(models.Run.study_id == target.study.id))

    th, rp = models.ToothHistory, models.RunPoint
    histories = session.execute(
        select(th.id, th.run_id, th.direction, th.point_index, th.pair, th.mesh_frequency_hz)
        .where(of_runs(th.run_id))).all()
    summaries = {(p.run_id, p.direction, p.point_index): p for p in session.execute(
        select(rp.run_id, rp.direction, rp.point_index, rp.regime, rp.separation_fraction,
               rp.max_pair_force).where(of_runs(rp.run_id)))}
    groups: dict[tuple[uuid.UUID, str, int], dict[int, tuple[uuid.UUID, float]]] = {}
    for h in histories:
        if h.run_id in by_id:
            groups.setdefault((h.run_id, h.direction, h.point_index), {})[h.pair] = (
                h.id, h.mesh_frequency_hz)
    if not groups:
        raise DurabilityConflict(
            "no per-tooth force histories stored: an NLTV study with a multi-point mesh "
            "(mesh.model 'multi') and analysis.store_tooth_histories stores them")
    torques = {r.id: recorded_torque(r) for r in runs}
    refs = []
    for (run_id, direction, point), by_pair in groups.items():
        pairs = pair_class_order(by_pair)
        frequency = by_pair[pairs[0]][1]
        row = summaries.get((run_id, direction, point))
        sep = row.separation_fraction if row is not None else None
        top = row.max_pair_force if row is not None else None
        refs.append(PointRef(
            label=point_label(by_id[run_id].index, direction, point), run_id=run_id,
            run_index=by_id[run_id].index, direction=direction, point_index=point,
            mesh_frequency_hz=frequency,
            pinion_speed_rpm=60.0 * frequency / design.teeth.pinion,
            pinion_torque=torques[run_id], regime=row.regime if row is not None else None,
            separation_fraction=float(sep) if sep is not None else 0.0,
            max_pair_force=float(top) if top is not None and math.isfinite(top) else 0.0,
            history_ids=tuple(by_pair[p][0] for p in pairs), pairs=tuple(pairs)))
    refs.sort(key=lambda r: (r.run_index, r.direction, r.point_index))
    return refs


def _match(entry: DutyPointSpec, refs: Sequence[PointRef], where: str) -> PointRef:
    if entry.point is not None:
        for ref in refs:
            if ref.label == entry.point:
                return ref
        shown = ", ".join(r.label for r in refs[:20])
        raise DurabilityInputError(f"{where}.point",
                                   f"no simulated point {entry.point!r} (have {shown})")
    speed = float(entry.pinion_speed_rpm or 0.0)
    near = [r for r in refs if abs(r.pinion_speed_rpm - speed) <= SPEED_TOLERANCE
            * r.pinion_speed_rpm]
    if not near:
        speeds = ", ".join(f"{n:.6g}" for n in sorted({r.pinion_speed_rpm for r in refs}))
        raise DurabilityInputError(
            f"{where}.pinion_speed_rpm",
            f"no simulated point within {SPEED_TOLERANCE:.0%} of {speed:g} rpm "
            f"(simulated pinion speeds, rpm: {speeds})")
    torque = abs(entry.pinion_torque) if entry.pinion_torque is not None else None

    def key(r: PointRef) -> tuple[float, float, float]:
        gap = 0.0 if torque is None else abs(math.log(torque / r.pinion_torque))
        return (round(abs(r.pinion_speed_rpm - speed), 9), gap, -r.max_pair_force)

    return min(near, key=key)


def resolve_duty(request: DurabilityRequest, refs: Sequence[PointRef]
                 ) -> tuple[dict[str, Any] | None, list[PointRef]]:
    """The duty as :func:`solver.durability.duty_from_mapping` takes it (points by label;
    ``None`` for the default duty) and the simulated point of each duty point.

    Raises
    ------
    DurabilityInputError
        At ``duty.<i>.pinion_speed_rpm`` or ``duty.<i>.point`` for a point nothing matches.
    """
    if request.duty is None:
        return None, list(refs)
    matched, entries = [], []
    for i, entry in enumerate(request.duty):
        ref = _match(entry, refs, f"duty.{i}")
        matched.append(ref)
        out: dict[str, Any] = {"point": ref.label, "label": entry.label or ref.label,
                               "pinion_torque": (entry.pinion_torque
                                                 if entry.pinion_torque is not None
                                                 else ref.pinion_torque)}
        if entry.time_share is not None:
            out["time_share"] = entry.time_share
        else:
            out["duration_s"] = entry.duration_s
        entries.append(out)
    mapping: dict[str, Any] = {"points": entries}
    if request.duty[0].time_share is not None:
        mapping["block_duration_s"] = request.block_duration_s
    return mapping, matched


def check_request(request: DurabilityRequest, design: Design, refs: Sequence[PointRef]) -> None:
    """Everything about a request that can be checked without the histories: the material,
    the stress factors, the duty's points (located errors)."""
    base_material(request)
    stress_factors(request, design)
    resolve_duty(request, refs)


def submit_durability(session: Session, *, study: models.Study, run: models.Run | None,
                      request: DurabilityRequest) -> models.DurabilityAnalysis:
    """Check the request against its target, add the analysis and its outbox message
    (dispatched after the caller commits); flushes, never commits.

    Raises
    ------
    DurabilityConflict
        The target cannot be analysed (409).
    DurabilityInputError
        The request does not fit the target (422).
    """
    target = analysis_target(session, study, run)
    check_request(request, target.design, point_refs(session, target))
    analysis = models.DurabilityAnalysis(
        id=uuid.uuid4(), project_id=study.project_id, study_id=study.id,
        run_id=run.id if run is not None else None, scope="run" if run is not None else "study",
        spec=request.model_dump(mode="json"), state=AnalysisState.queued, attempts=0,
        generation=1,
        worker="", error="")
    session.add(analysis)
    session.flush()
    enqueue_durability(session, analysis)
    return analysis


def target_provenance(target: Target, design: models.Design) -> dict[str, Any]:
    """Which study, runs and design an analysis reads (ids and the design's content hash)."""
    return {"scope": target.scope, "study_id": str(target.study.id),
            "study_name": target.study.name, "run_ids": [str(r.id) for r in target.runs],
            "run_indices": [r.index for r in target.runs], "design_id": str(design.id),
            "design_hash": design.content_hash}
