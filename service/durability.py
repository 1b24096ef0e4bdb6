"""Durability analyses of finished runs and studies: the request, its checks against the stored
results, the computation a worker runs on the stored per-tooth force histories, and the rows
the API serves and exports.

An analysis (:class:`~service.db.models.DurabilityAnalysis`) has a *scope*: one succeeded
NLTV run, or a completed study whose runs differ in nothing but the pinion torque (one design
at several torques: the K_v map spans the study's torque × speed points and the duty cycle may
visit any of them). Every simulated operating point that has stored tooth histories becomes a
:class:`solver.durability.SimulatedPoint` labelled ``run<index>:<direction>/<point>``.

The duty cycle is a list of operating points, each at a pinion speed (matched to the simulated
point of nearest speed within :data:`SPEED_TOLERANCE`; of several, the nearest torque, then the
larger peak tooth-pair force) or at a named simulated ``point``, with a signed pinion torque
(default: the simulated one; another torque scales the simulated history by |T|/T_sim, the
library's linear approximation) and a duration (s) or time share of ``block_duration_s``.
Without a duty every simulated point gets an equal share of the block at its own torque
(:func:`solver.durability.default_duty`).

Damage is computed for each Miner variant of ``miner_variants`` (default elementary and
Haibach): the variant replaces the ``miner`` of both S-N curves of the material, so the
material mapping itself may not set ``miner``.

Results: one :class:`~service.db.models.DurabilityDamage` row per variant, member, flank,
mode and tooth (the columns of ``hypodyn durability``'s table, plus ``main_cycles_per_block``,
the cycles that start from zero force: one per loaded pass); one
:class:`~service.db.models.DurabilityKv` row per simulated point; and the analysis' ``summary``
(K_v map, T_eq, LDD/LRD, worst teeth) and ``provenance`` (tooth-history ids, runs, study,
solver version, material data and stress factors used, the resolved duty).
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from itertools import pairwise
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pyarrow as pa  # type: ignore[import-untyped]
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from sqlalchemy import select
from sqlalchemy.orm import Session

from service.cli.durability import (
    DEFAULT_BLOCK_S,
    DEFAULT_REQUIRED_LIFE_H,
    UNITS,
    damage_rows,
    pair_class_order,
    study_report,
)
from service.db import models
from service.dispatch import enqueue_durability
from service.export import hypodyn_version, with_metadata
from service.jsonsafe import json_safe
from service.studies import StudySpec, apply_parameters, utcnow
from solver.design import Design, parse_design
from solver.durability import (
    FLANKS,
    MEMBERS,
    DurabilityStudy,
    DutyCycle,
    DynamicFactorMap,
    MaterialData,
    MinerVariant,
    SimulatedPoint,
    StressFactors,
    default_duty,
    durability_study,
    duty_from_mapping,
    duty_load_distribution,
    material_from_mapping,
    stress_factors_from_mapping,
    tooth_spectra,
)
from solver.errors import SolverInputError

FloatArray = npt.NDArray[np.float64]

#: Relative speed mismatch within which a duty point's speed matches a simulated point.
SPEED_TOLERANCE = 0.01
#: The one design field a study analysis lets its runs vary.
TORQUE_PATH = "operating.pinion_torque"
#: Miner variants computed when the request names none.
DEFAULT_MINER_VARIANTS: tuple[MinerVariant, ...] = ("elementary", "haibach")
#: LDD/LRD bins between min(0, T) and max(0, T) of the duty when no edges are given.
DEFAULT_TORQUE_BINS = 10
#: Longest stress-factor source text stored per row (the whole text is in the provenance).
SOURCE_LENGTH = 200
#: Columns of the damage table, in export order (the DurabilityDamage columns).
DAMAGE_COLUMNS = (
    "miner", "member", "flank", "mode", "tooth", "passes_per_block", "cycles_per_block",
    "main_cycles_per_block", "max_force_n", "max_stress_pa", "static_strength_pa",
    "static_ok", "damage_per_block", "life_blocks", "life_h", "safety_factor",
    "required_life_h", "stress_factor", "stress_factor_source", "sn_knee_stress_pa",
    "sn_knee_cycles", "sn_slope", "sn_slope_below_knee", "critical_damage",
    "block_duration_s", "wear_depth_per_block_m")
#: Damage columns whose NULL stands for +inf (never loaded; no static limit; Miner-original).
INFINITE_WHEN_NULL = ("static_strength_pa", "life_blocks", "life_h", "safety_factor",
                      "sn_slope_below_knee")
#: Units of the damage table's columns (those of ``hypodyn durability``, and the new ones).
DAMAGE_UNITS: dict[str, str] = {**UNITS, "main_cycles_per_block": "1", "sn_knee_cycles": "1",
                                "sn_slope": "1", "sn_slope_below_knee": "1",
                                "critical_damage": "1", "tooth": "", "static_ok": ""}

Member = Literal["pinion", "gear"]
Flank = Literal["drive", "coast"]


class DurabilityInputError(ValueError):
    """A request that does not fit its target: ``loc`` names the field (422)."""

    def __init__(self, loc: str, msg: str) -> None:
        self.loc, self.msg = loc, msg
        super().__init__(f"{loc}: {msg}")


class DurabilityConflict(ValueError):
    """The target cannot be analysed: not finished, no tooth histories, or a study whose runs
    vary more than the torque (409)."""


def _input_error(exc: SolverInputError, prefix: str = "") -> DurabilityInputError:
    """A library error ``"field.path: reason"`` as a located input error."""
    loc, sep, msg = str(exc).partition(": ")
    if not sep:
        return DurabilityInputError(prefix or "(root)", str(exc))
    return DurabilityInputError(f"{prefix}{loc}" if prefix else loc, msg)


# --------------------------------------------------------------------------------------------
# The request
# --------------------------------------------------------------------------------------------


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class DutyPointSpec(_In):
    """One operating point of the duty cycle."""

    pinion_speed_rpm: float | None = Field(
        default=None, gt=0.0,
        description="pinion speed, rpm: the simulated point of nearest speed within 1 % is "
                    "used (give this or point)")
    point: str | None = Field(
        default=None, min_length=1, max_length=200,
        description="label of a simulated point, run<index>:<direction>/<point> (give this or "
                    "pinion_speed_rpm)")
    pinion_torque: float | None = Field(
        default=None,
        description="pinion torque, N·m, signed (coast < 0); default the simulated torque; "
                    "another torque scales the simulated history by |T|/T_sim")
    duration_s: float | None = Field(default=None, ge=0.0,
                                     description="time at this point per block, s")
    time_share: float | None = Field(
        default=None, ge=0.0, description="share of block_duration_s (relative weights)")
    label: str | None = Field(default=None, max_length=200, description="name of the point")

    @model_validator(mode="after")
    def _one_of_each(self) -> DutyPointSpec:
        if (self.pinion_speed_rpm is None) == (self.point is None):
            raise ValueError("give exactly one of pinion_speed_rpm and point")
        if (self.duration_s is None) == (self.time_share is None):
            raise ValueError("give exactly one of duration_s and time_share")
        if self.pinion_torque == 0.0:
            raise ValueError("pinion_torque must not be 0")
        return self


class DurabilityRequest(_In):
    """What to compute: duty cycle, material, stress factors, required life, wear.

    Stresses in Pa, torques in N·m, speeds in rpm, durations in s, lives in h.
    """

    duty: list[DutyPointSpec] | None = Field(
        default=None, min_length=1, max_length=10_000,
        description="the duty block's operating points; default every simulated point at its "
                    "own torque with an equal share of block_duration_s")
    block_duration_s: float = Field(
        default=DEFAULT_BLOCK_S, gt=0.0,
        description="block duration of the default duty and of time shares, s")
    material: dict[str, Any] | None = Field(
        default=None,
        description="S-N material data (docs/durability.md §5: name, source, critical_damage, "
                    "bending/contact curves with knee_stress Pa, knee_cycles, slope, "
                    "slope_below_knee, static_cycles); missing fields keep the defaults "
                    "(case-carburized steel, ISO 6336 Eh MQ)")
    stress_factors: dict[str, Any] | None = Field(
        default=None,
        description="{member: {flank: {bending: c_F Pa/N, contact: c_H Pa/N^0.5}}}; anything "
                    "left out is derived from the blank")
    required_life_h: float = Field(default=DEFAULT_REQUIRED_LIFE_H, gt=0.0,
                                   description="life at which the safety factors are taken, h")
    wear_coefficient: float | None = Field(
        default=None, gt=0.0, description="Archard wear coefficient k_d, m²/N (no wear without)")
    miner_variants: list[MinerVariant] = Field(
        default_factory=lambda: list(DEFAULT_MINER_VARIANTS), min_length=1, max_length=3,
        description="Miner variants below the S-N knee to compute (original, elementary, "
                    "haibach)")
    residue: Literal["half", "periodic"] = Field(
        default="half", description="rainflow residue convention (ASTM half cycles or closed)")
    torque_bin_edges: list[float] | None = Field(
        default=None, min_length=2, max_length=1001,
        description="LDD/LRD torque bin edges, N·m, increasing; default 10 bins over "
                    "[min(0, T), max(0, T)] of the duty")

    @model_validator(mode="after")
    def _consistent(self) -> DurabilityRequest:
        if len(set(self.miner_variants)) != len(self.miner_variants):
            raise ValueError("miner_variants: each variant at most once")
        if self.duty is not None:
            shares = {p.time_share is not None for p in self.duty}
            if len(shares) > 1:
                raise ValueError("duty: every point needs a time_share, or every point a "
                                 "duration_s (not a mix)")
            total = sum((p.time_share if p.time_share is not None else p.duration_s) or 0.0
                        for p in self.duty)
            if total <= 0.0:
                raise ValueError("duty: the durations (or time shares) sum to 0; the block "
                                 "needs a positive duration")
        edges = self.torque_bin_edges
        if edges is not None and any(b <= a for a, b in pairwise(edges)):
            raise ValueError("torque_bin_edges: must be strictly increasing")
        return self


def base_material(request: DurabilityRequest) -> MaterialData:
    """The request's material (defaults for missing fields); located errors."""
    data = request.material or {}
    for mode in ("bending", "contact"):
        curve = data.get(mode)
        if isinstance(curve, Mapping) and "miner" in curve:
            raise DurabilityInputError(f"material.{mode}.miner",
                                       "the Miner variants are chosen with miner_variants")
    try:
        return material_from_mapping(data)
    except SolverInputError as exc:
        raise _input_error(exc) from None


def variant_material(material: MaterialData, miner: MinerVariant) -> MaterialData:
    """``material`` with Miner variant ``miner`` below the knee of both curves."""
    return replace(material, bending=replace(material.bending, miner=miner),
                   contact=replace(material.contact, miner=miner))


def stress_factors(request: DurabilityRequest, design: Design
                   ) -> dict[tuple[Member, Flank], StressFactors]:
    """The request's stress factors, the rest derived from the blank; located errors."""
    try:
        return stress_factors_from_mapping(request.stress_factors or {}, design)
    except SolverInputError as exc:
        raise _input_error(exc) from None


# --------------------------------------------------------------------------------------------
# The target: runs, their design, their simulated points
# --------------------------------------------------------------------------------------------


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


def _variant(design: models.Design, run: models.Run) -> Design:
    base = parse_design(design.body).model_dump(mode="json")
    return apply_parameters(base, run.parameters)


def _run_torque(run: models.Run, spec: StudySpec, design: Design) -> float:
    """The torque the run was simulated at, N·m: its summary's, else the spec's rule (the
    mesh torque, else the run's ``operating.pinion_torque``, else the design's)."""
    for torque in ((run.summary or {}).get("pinion_torque"), spec.mesh.torque,
                   run.parameters.get(TORQUE_PATH)):
        if isinstance(torque, int | float) and not isinstance(torque, bool) and torque > 0:
            return float(torque)
    return design.operating.pinion_torque


@dataclass(frozen=True, eq=False)
class Target:
    """What an analysis reads: the study (and its parsed spec), the runs and their design."""

    study: models.Study
    spec: StudySpec
    runs: list[models.Run]
    design: Design
    scope: Literal["run", "study"]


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
    design = session.get_one(models.Design, study.design_id)
    if run is not None:
        if run.state != "succeeded":
            raise DurabilityConflict(f"run is {run.state}: durability needs a succeeded run")
        return Target(study, spec, [run], _variant(design, run), "run")
    if study.state != "completed":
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
    return Target(study, spec, runs, _variant(design, runs[0]), "study")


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
    torques = {r.id: _run_torque(r, target.spec, design) for r in runs}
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


# --------------------------------------------------------------------------------------------
# The duty cycle
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Submission and the state machine
# --------------------------------------------------------------------------------------------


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
        spec=request.model_dump(mode="json"), state="queued", attempts=0, generation=1,
        worker="", error="")
    session.add(analysis)
    session.flush()
    enqueue_durability(session, analysis.id, analysis.generation)
    return analysis


def lock_analysis(session: Session, analysis_id: uuid.UUID) -> models.DurabilityAnalysis | None:
    """The analysis row, locked for this transaction, refreshed."""
    query = (select(models.DurabilityAnalysis).where(models.DurabilityAnalysis.id == analysis_id)
             .with_for_update().execution_options(populate_existing=True))
    return session.scalars(query).one_or_none()


def end_analysis(analysis: models.DurabilityAnalysis, state: str, error: str = "") -> None:
    """Move ``analysis`` to ``succeeded`` or ``failed`` (lease released)."""
    analysis.state, analysis.error, analysis.lease = state, error, None
    analysis.finished_at = utcnow()


def requeue_analysis(analysis: models.DurabilityAnalysis, reason: str, max_attempts: int
                     ) -> bool:
    """After a lost worker: queued again for a new attempt (attempts and generation + 1, lease
    dropped; True), or ``failed`` once ``max_attempts`` attempts have started (False). The row
    must be locked; the caller sends the new generation's message, if one is needed."""
    if analysis.attempts >= max_attempts:
        end_analysis(analysis, "failed", f"{reason}; {analysis.attempts} attempts started, "
                                         f"max_attempts={max_attempts}")
        return False
    analysis.lease = None
    analysis.generation += 1
    analysis.attempts += 1
    analysis.state, analysis.error, analysis.heartbeat_at = "queued", reason, utcnow()
    return True


# --------------------------------------------------------------------------------------------
# The computation (no database access)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DurabilityInputs:
    """Everything :func:`compute_durability` needs, as plain data.

    ``histories`` maps a ToothHistory id to its samples, shape (n, 4): time (s), roll angle
    (rad), force (N), quasi-static force (N).
    """

    request: DurabilityRequest
    design: Design
    refs: tuple[PointRef, ...]
    histories: Mapping[uuid.UUID, FloatArray]
    provenance: dict[str, Any]


@dataclass(frozen=True, eq=False)
class DurabilityOutcome:
    """What the worker stores: damage rows and K_v rows (column → value, None where not
    finite), the summary and the provenance (JSON-safe)."""

    damage: list[dict[str, Any]]
    kv: list[dict[str, Any]]
    summary: dict[str, Any]
    provenance: dict[str, Any]


def simulated_point(ref: PointRef, histories: Mapping[uuid.UUID, FloatArray]) -> SimulatedPoint:
    """The library's point of ``ref``: force and quasi-static force per history, time-ordered."""
    force, quasi = [], []
    for hid in ref.history_ids:
        samples = histories[hid]
        order = np.argsort(samples[:, 0], kind="stable")
        force.append(samples[order, 2])
        quasi.append(samples[order, 3])
    return SimulatedPoint(ref.label, ref.pinion_speed_rpm, ref.pinion_torque, tuple(force),
                          tuple(quasi), ref.regime, ref.separation_fraction)


def main_cycles(duty: DutyCycle, design: Design, residue: Literal["half", "periodic"]
                ) -> dict[tuple[str, str], FloatArray]:
    """Cycles per block that start from zero force, per (member, flank), shape (n_teeth,):
    one per loaded pass of a history that starts and ends unloaded."""
    out: dict[tuple[str, str], FloatArray] = {}
    for member in MEMBERS:
        for flank in FLANKS:
            spectra = tooth_spectra(duty, member, flank, design.teeth.pinion, design.teeth.gear,
                                    residue=residue)
            out[(member, flank)] = np.array(
                [float(np.sum(c.count[c.valley == 0.0])) for c in spectra.cycles])
    return out


def _torque_edges(request: DurabilityRequest, duty: DutyCycle) -> FloatArray:
    if request.torque_bin_edges is not None:
        return np.asarray(request.torque_bin_edges, dtype=np.float64)
    torques = [p.pinion_torque for p in duty.points]
    return np.linspace(min(0.0, *torques), max(0.0, *torques), DEFAULT_TORQUE_BINS + 1)


def _damage_record(row: Mapping[str, Any], miner: str,
                   main: Mapping[tuple[str, str], FloatArray]) -> dict[str, Any]:
    record = {c: row.get(c) for c in DAMAGE_COLUMNS}
    record["miner"] = miner
    record["main_cycles_per_block"] = float(main[(row["member"], row["flank"])][row["tooth"]])
    record["stress_factor_source"] = str(row["stress_factor_source"])[:SOURCE_LENGTH]
    out: dict[str, Any] = json_safe(record)
    return out


def _factors_provenance(factors: Mapping[tuple[Member, Flank], StressFactors]
                        ) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for (member, flank), f in factors.items():
        out.setdefault(member, {})[flank] = {"bending_pa_per_n": f.bending,
                                             "contact_pa_per_sqrt_n": f.contact,
                                             "source": f.source}
    return out


def compute_durability(inputs: DurabilityInputs) -> DurabilityOutcome:
    """Damage per tooth for every Miner variant, K_v per point and as a map, T_eq, LDD/LRD.

    Raises
    ------
    SolverInputError, DurabilityInputError
        The library's or the duty's located input errors.
    """
    request, design, refs = inputs.request, inputs.design, inputs.refs
    points = [simulated_point(r, inputs.histories) for r in refs]
    mapping, matched = resolve_duty(request, refs)
    block = request.block_duration_s
    duty = (duty_from_mapping(mapping, points, block_duration=block) if mapping is not None
            else default_duty(points, block))
    factors = stress_factors(request, design)
    material = base_material(request)
    studies: dict[str, DurabilityStudy] = {}
    for miner in request.miner_variants:
        studies[miner] = durability_study(
            design, points, duty, material=variant_material(material, miner),
            stress_factors=factors, required_life=request.required_life_h * 3600.0,
            residue=request.residue, wear_coefficient=request.wear_coefficient)
    main = main_cycles(duty, design, request.residue)
    damage = [_damage_record(row, miner, main) for miner, study in studies.items()
              for row in damage_rows(study, {})]
    kv = []
    for ref, point in zip(refs, points, strict=True):
        k = point.kv_point()
        kv.append(json_safe({
            "run_id": ref.run_id, "direction": ref.direction, "point_index": ref.point_index,
            "label": ref.label, "mesh_frequency_hz": ref.mesh_frequency_hz,
            "pinion_speed_rpm": ref.pinion_speed_rpm, "pinion_torque": ref.pinion_torque,
            "dynamic_factor": k.dynamic_factor, "contact_loss": bool(k.contact_loss),
            "tooth_contact_loss": bool(k.tooth_contact_loss), "regime": ref.regime or "",
            "tooth_history_ids": [str(h) for h in ref.history_ids]}))
    reports = {m: study_report(s, None, {}, []) for m, s in studies.items()}
    first = reports[request.miner_variants[0]]
    ldd = duty_load_distribution(duty, _torque_edges(request, duty),
                                 ratio=design.teeth.gear / design.teeth.pinion)
    duty_rows = [{**row, "point": ref.label, "simulated_torque": ref.pinion_torque,
                  "torque_scale": abs(row["pinion_torque"]) / ref.pinion_torque,
                  "tooth_history_ids": [str(h) for h in ref.history_ids]}
                 for row, ref in zip(first["duty"], matched, strict=True)]
    summary: dict[str, Any] = json_safe({
        "block_duration_s": duty.duration,
        "required_life_h": request.required_life_h,
        "miner_variants": list(request.miner_variants),
        "equivalent_torque": first["equivalent_torque"],
        "worst": [{"miner": m, **w} for m, rep in reports.items() for w in rep["worst"]],
        "dynamic_factor": first["dynamic_factor"],
        "load_distribution": {
            "torque_edges_n_m": ldd.edges, "duration_s": ldd.duration,
            "pinion_revolutions": ldd.pinion_revolutions,
            "gear_revolutions": ldd.gear_revolutions,
            "duration_outside_s": ldd.duration_outside},
        "duty": duty_rows,
        "points": len(refs),
        "tooth_histories": sum(len(r.history_ids) for r in refs),
    })
    provenance: dict[str, Any] = json_safe({
        **inputs.provenance,
        "solver_version": hypodyn_version(),
        "counting": f"rainflow {importlib.metadata.version('rainflow')} ASTM E1049 3-point, "
                    f"residue={request.residue}",
        "material": {m: asdict(s.material) for m, s in studies.items()},
        "stress_factors": _factors_provenance(factors),
        "duty": duty_rows,
        "points": [r.provenance() for r in refs],
        "tooth_history_ids": sorted(str(h) for r in refs for h in r.history_ids),
    })
    return DurabilityOutcome(damage, kv, summary, provenance)


def target_provenance(target: Target, design: models.Design) -> dict[str, Any]:
    """Which study, runs and design an analysis reads (ids and the design's content hash)."""
    return {"scope": target.scope, "study_id": str(target.study.id),
            "study_name": target.study.name, "run_ids": [str(r.id) for r in target.runs],
            "run_indices": [r.index for r in target.runs], "design_id": str(design.id),
            "design_hash": design.content_hash}


# --------------------------------------------------------------------------------------------
# Reading results back
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DamageSeries:
    """One member, flank and mode's damage per tooth (for :mod:`service.plots`)."""

    member: str
    flank: str
    mode: str
    damage: FloatArray


def damage_series(rows: Iterable[models.DurabilityDamage], miner: str) -> list[DamageSeries]:
    """The damage rows of one Miner variant grouped per member, flank and mode, by tooth."""
    groups: dict[tuple[str, str, str], dict[int, float]] = {}
    for r in rows:
        if r.miner == miner:
            groups.setdefault((r.member, r.flank, r.mode), {})[r.tooth] = r.damage_per_block
    return [DamageSeries(m, f, mode, np.array([teeth[j] for j in sorted(teeth)]))
            for (m, f, mode), teeth in groups.items()]


def export_record(row: models.DurabilityDamage) -> dict[str, Any]:
    """A damage row for export: NULL back to +inf where it stands for infinity."""
    record = {c: getattr(row, c) for c in DAMAGE_COLUMNS}
    for c in INFINITE_WHEN_NULL:
        if record[c] is None:
            record[c] = math.inf
    return record


def stored_dynamic_factor_map(summary: Mapping[str, Any]) -> DynamicFactorMap:
    """The K_v map of an analysis' summary: speeds (n_s,) rpm, torques (n_t,) N·m, K_v
    (n_t, n_s) with NaN where undefined, and the boolean masks."""
    kv = summary["dynamic_factor"]
    shape = (len(kv["pinion_torque"]), len(kv["pinion_speed_rpm"]))
    values = [[math.nan if x is None else x for x in row] for row in kv["kv"]]

    def mask(name: str) -> npt.NDArray[np.bool_]:
        return np.asarray(kv[name], dtype=bool).reshape(shape)

    return DynamicFactorMap(
        pinion_speed_rpm=np.asarray(kv["pinion_speed_rpm"], dtype=np.float64),
        pinion_torque=np.asarray(kv["pinion_torque"], dtype=np.float64),
        dynamic_factor=np.asarray(values, dtype=np.float64).reshape(shape),
        simulated=mask("simulated"), contact_loss=mask("contact_loss"),
        tooth_contact_loss=mask("tooth_contact_loss"))


#: Provenance columns of every exported damage row.
EXPORT_PROVENANCE_COLUMNS = ("analysis_id", "solver_version", "material")
_TEXT = ("miner", "member", "flank", "mode", "stress_factor_source", *EXPORT_PROVENANCE_COLUMNS)


def damage_table(analysis: models.DurabilityAnalysis, rows: Iterable[models.DurabilityDamage]
                 ) -> tuple[pa.Table, list[str]]:
    """The damage export of a succeeded analysis (+inf where the database holds NULL for
    infinity), with units, provenance and the request in the schema metadata (``hypodyn.*``
    keys, JSON text), and the same as ``key: value`` lines for a CSV header."""
    provenance = analysis.provenance or {}
    materials = provenance.get("material", {})
    records = []
    for row in rows:
        record = export_record(row)
        record["analysis_id"] = str(analysis.id)
        record["solver_version"] = provenance.get("solver_version", "")
        record["material"] = materials.get(row.miner, {}).get("name", "")
        records.append(record)
    columns = (*DAMAGE_COLUMNS, *EXPORT_PROVENANCE_COLUMNS)

    def kind(name: str) -> pa.DataType:
        if name in _TEXT:
            return pa.string()
        return {"tooth": pa.int32(), "static_ok": pa.bool_()}.get(name, pa.float64())

    table = pa.table({c: pa.array([r[c] for r in records], kind(c)) for c in columns})
    meta = {"hypodyn.version": hypodyn_version(), "hypodyn.table": "durability_damage",
            "hypodyn.analysis_id": str(analysis.id), "hypodyn.scope": analysis.scope,
            "hypodyn.study_id": str(analysis.study_id),
            "hypodyn.run_id": str(analysis.run_id or ""),
            "hypodyn.units": json.dumps(DAMAGE_UNITS),
            "hypodyn.provenance": json.dumps(provenance, separators=(",", ":")),
            "hypodyn.spec": json.dumps(analysis.spec, separators=(",", ":"))}
    return with_metadata(table, meta), [f"{k}: {v}" for k, v in meta.items()]
