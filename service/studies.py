"""Parameter studies: the specification, its expansion into runs, and study-level transitions.

A :class:`StudySpec` names the mesh source, the analysis and a parameter space over design
field paths (``"backlash"``, ``"supports.pinion.stiffness[0]"``). :func:`submit_study` expands
the space, validates every design variant *before* writing anything, and adds the study, one
run per parameter point and one outbox message per run (enqueued by
:func:`service.dispatch.dispatch_pending` after the caller commits).

Run state lives in our database (service.md §4.5): a run's ``checkpoint`` JSON holds the chunk
size, the dispatch generation and, while a process computes a chunk, its *lease*
(``{"token", "chunk", "generation", "worker", "since"}``). Every transition locks the study row
first and the run row second (``SELECT … FOR UPDATE``; SQLite serialises writers with
``BEGIN IMMEDIATE``), so the run that ends last moves its study to a terminal state exactly
once, without a chord (§4.4).
"""

from __future__ import annotations

import itertools
import math
import re
import types
import typing
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal, Union

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from scipy.stats import qmc
from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.db import models
from solver.design import Design, parse_design
from solver.errors import SolverInputError

#: Most runs one study may expand into.
MAX_RUNS = 10_000
#: Most mesh frequencies of one sweep.
MAX_SWEEP_POINTS = 5_000
#: The Celery task (and embedded job) that computes one chunk of a run.
RUN_CHUNK_TASK = "hypodyn.run_chunk"

ParameterValue = float | int


class StudySpecError(ValueError):
    """A study specification that cannot run: ``loc`` names the field, ``msg`` the reason."""

    def __init__(self, loc: str, msg: str) -> None:
        self.loc, self.msg = loc, msg
        super().__init__(f"{loc}: {msg}")


# --------------------------------------------------------------------------------------------
# Design field paths
# --------------------------------------------------------------------------------------------

_PATH = re.compile(r"^[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)*$")
_TOKEN = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")


def _tokens(path: str) -> list[str | int]:
    if not _PATH.match(path):
        raise ValueError(f"{path!r} is not a field path (e.g. 'supports.pinion.stiffness[0]')")
    return [name if name else int(index) for name, index in _TOKEN.findall(path)]


def _strip(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _members(tp: Any) -> list[Any]:
    """The non-None alternatives of a union (or ``[tp]``)."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        return [_strip(a) for a in typing.get_args(tp) if a is not type(None)]
    return [tp]


def _leaf_kind(tp: Any, path: str, tokens: Sequence[str | int]) -> Literal["float", "int"]:
    """Walk ``tokens`` through the type ``tp``; the numeric kind of the leaf, or ValueError."""
    errors: list[str] = []
    for member in _members(_strip(tp)):
        try:
            return _walk(member, path, tokens)
        except ValueError as exc:
            errors.append(str(exc))
    raise ValueError(errors[0])


def _walk(tp: Any, path: str, tokens: Sequence[str | int]) -> Literal["float", "int"]:
    if not tokens:
        if tp is float:
            return "float"
        if tp is int:
            return "int"
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            raise ValueError(f"{path!r} is a group of fields, not a number; name one of: "
                             + ", ".join(tp.model_fields))
        if typing.get_origin(tp) is tuple:
            raise ValueError(f"{path!r} is a vector, not a number; index it as {path}[i]")
        raise ValueError(f"{path!r} is not a numeric field")
    head, rest = tokens[0], tokens[1:]
    if isinstance(head, str):
        if not (isinstance(tp, type) and issubclass(tp, BaseModel)):
            raise ValueError(f"{path!r}: {head!r} follows a number or vector, which has no fields")
        if head not in tp.model_fields:
            raise ValueError(f"{path!r}: unknown field {head!r} (known: "
                             + ", ".join(tp.model_fields) + ")")
        return _leaf_kind(tp.model_fields[head].annotation, path, rest)
    if typing.get_origin(tp) is not tuple:
        raise ValueError(f"{path!r}: [{head}] indexes something that is not a vector")
    args = typing.get_args(tp)
    if len(args) == 2 and args[1] is Ellipsis:
        return _leaf_kind(args[0], path, rest)
    if head >= len(args):
        raise ValueError(f"{path!r}: index {head} is out of range (the vector has {len(args)})")
    return _leaf_kind(args[head], path, rest)


def field_kind(path: str) -> Literal["float", "int"]:
    """Whether the design field at ``path`` holds a float or an int; ValueError naming the
    unknown segment or why the field cannot be varied."""
    return _leaf_kind(Design, path, _tokens(path))


def apply_parameters(base: Mapping[str, Any], parameters: Mapping[str, ParameterValue]) -> Design:
    """The design ``base`` (a design's JSON, defaults filled) with ``parameters`` set.

    Raises
    ------
    StudySpecError
        If a path crosses an absent optional block or a vector is shorter than the index.
    SolverInputError
        If the variant is not a valid design (the message lists every invalid field).
    """
    body: dict[str, Any] = _deep_copy(base)
    for path, value in parameters.items():
        node: Any = body
        tokens = _tokens(path)
        for i, token in enumerate(tokens):
            last = i == len(tokens) - 1
            where = path if last else _join(tokens[: i + 1])
            if isinstance(token, str):
                if not isinstance(node, dict) or node.get(token) is None:
                    if last and isinstance(node, dict):
                        node[token] = value
                        break
                    raise StudySpecError(f"space.parameters.{path}",
                                         f"the design has no {where!r} block to vary")
            elif not isinstance(node, list) or token >= len(node):
                size = len(node) if isinstance(node, list) else 0
                raise StudySpecError(f"space.parameters.{path}",
                                     f"the design's {_join(tokens[:i])!r} has {size} entries, "
                                     f"index {token} is out of range")
            if last:
                node[token] = value
            else:
                node = node[token]
    return parse_design(body)


def _join(tokens: Sequence[str | int]) -> str:
    out = ""
    for t in tokens:
        out += f"[{t}]" if isinstance(t, int) else (f".{t}" if out else t)
    return out


def _deep_copy(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _deep_copy(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_deep_copy(v) for v in obj]
    return obj


# --------------------------------------------------------------------------------------------
# The specification
# --------------------------------------------------------------------------------------------


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class MeshSpec(_Spec):
    """Where each run's mesh parameters come from."""

    kind: Literal["ltca", "builtin", "constant"] = Field(
        description="an uploaded LTCA dataset, the built-in LTCA of each design variant, or the "
                    "design's constant single-point mesh (mesh_constant)")
    ltca_dataset_id: uuid.UUID | None = Field(
        default=None, description="the LTCA dataset (kind 'ltca' only)")
    model: Literal["single", "multi"] = Field(
        default="multi", description="one mesh interface, or one per tooth pair (ltca, builtin)")
    torque: float | None = Field(
        default=None, gt=0.0,
        description="pinion torque of the mesh synthesis and of the run, N·m; default the "
                    "design variant's operating.pinion_torque")

    @model_validator(mode="after")
    def _dataset(self) -> MeshSpec:
        if self.kind == "ltca" and self.ltca_dataset_id is None:
            raise ValueError("ltca_dataset_id is required with kind 'ltca'")
        if self.kind != "ltca" and self.ltca_dataset_id is not None:
            raise ValueError(f"ltca_dataset_id is only used with kind 'ltca', not {self.kind!r}")
        return self


class SweepSpec(_Spec):
    """Mesh frequencies, linearly spaced from start_hz to stop_hz."""

    start_hz: float = Field(gt=0.0, description="lowest mesh frequency, Hz")
    stop_hz: float = Field(gt=0.0, description="highest mesh frequency, Hz")
    n: int = Field(ge=1, le=MAX_SWEEP_POINTS, description="number of mesh frequencies")
    mode: Literal["independent", "continuation"] = Field(
        default="independent",
        description="NLTV: every point from the static state, or each from the previous one")
    direction: Literal["up", "down", "both"] = Field(
        default="both", description="NLTV continuation: sweep up, down or both ways")

    @model_validator(mode="after")
    def _range(self) -> SweepSpec:
        if self.n > 1 and not self.start_hz < self.stop_hz:
            raise ValueError(f"start_hz ({self.start_hz:g} Hz) must be below stop_hz "
                             f"({self.stop_hz:g} Hz) when n > 1")
        return self

    def frequencies(self) -> npt.NDArray[np.float64]:
        """The mesh frequencies, shape (n,), Hz, ascending."""
        if self.n == 1:
            return np.array([self.start_hz])
        return np.linspace(self.start_hz, self.stop_hz, self.n)


class AnalysisSpec(_Spec):
    """What each run computes."""

    kind: Literal["modes", "lti", "nltv"] = Field(
        description="natural frequencies, linear frequency response, or nonlinear time-varying "
                    "steady states over a sweep")
    sweep: SweepSpec | None = Field(default=None, description="required for lti and nltv")
    record_cycles: int = Field(default=32, ge=1, le=1024,
                               description="NLTV: steady-state mesh cycles recorded per point")
    store_tooth_histories: bool = Field(
        default=True, description="NLTV, multi-point mesh: store per-tooth force histories")

    @model_validator(mode="after")
    def _sweep(self) -> AnalysisSpec:
        if self.kind in ("lti", "nltv") and self.sweep is None:
            raise ValueError(f"sweep is required for kind {self.kind!r}")
        if self.kind == "modes" and self.sweep is not None:
            raise ValueError("sweep is not used by kind 'modes'")
        return self


class Range(_Spec):
    """Bounds of a sampled parameter (lhs, sobol), in the SI unit of the design field."""

    low: float = Field(description="lower bound, SI unit of the field")
    high: float = Field(description="upper bound, SI unit of the field")

    @model_validator(mode="after")
    def _ordered(self) -> Range:
        if not self.low < self.high:
            raise ValueError(f"low ({self.low:g}) must be below high ({self.high:g})")
        return self


class SpaceSpec(_Spec):
    """The parameter space: design field path → values (list, grid) or bounds (lhs, sobol)."""

    kind: Literal["list", "grid", "lhs", "sobol"] = Field(
        default="list",
        description="list: equal-length lists zipped; grid: Cartesian product; lhs: Latin "
                    "hypercube; sobol: scrambled Sobol' sequence (n a power of two)")
    parameters: dict[str, list[float] | Range] = Field(
        default_factory=dict,
        description="design field path (e.g. 'supports.pinion.stiffness[0]') → list of values "
                    "(list, grid) or {low, high} (lhs, sobol), in the field's SI unit; "
                    "empty: one run of the design as it is")
    n: int | None = Field(default=None, ge=1, le=MAX_RUNS,
                          description="number of samples (lhs, sobol only)")
    seed: int | None = Field(default=None, ge=0,
                             description="sampler seed (lhs, sobol); default drawn at submission "
                                         "and stored with the study")

    @field_validator("parameters", mode="before")
    @classmethod
    def _paths(cls, v: Any) -> Any:
        if not isinstance(v, dict):
            return v
        out: dict[str, Any] = {}
        for path, values in v.items():
            field_kind(str(path))
            if isinstance(values, list):
                if not values:
                    raise ValueError(f"{path!r}: the list of values is empty")
                for i, x in enumerate(values):
                    if (isinstance(x, bool) or not isinstance(x, int | float)
                            or not math.isfinite(x)):
                        raise ValueError(f"{path!r}: value {i} ({x!r}) is not a finite number")
            elif isinstance(values, dict):
                try:
                    values = Range.model_validate(values)
                except ValidationError as err:
                    raise ValueError(f"{path!r}: {spec_error_text(err)}") from None
            elif not isinstance(values, Range):
                raise ValueError(f"{path!r}: give a list of values (list, grid) or "
                                 "{low, high} (lhs, sobol)")
            out[path] = values
        return out

    @model_validator(mode="after")
    def _consistent(self) -> SpaceSpec:
        sampled = self.kind in ("lhs", "sobol")
        for path, values in self.parameters.items():
            if sampled and not isinstance(values, Range):
                raise ValueError(f"parameters.{path}: {self.kind} needs {{low, high}}, "
                                 "not a list of values")
            if not sampled and isinstance(values, Range):
                raise ValueError(f"parameters.{path}: {self.kind} needs a list of values, "
                                 "not {low, high}")
        if sampled:
            if self.n is None:
                raise ValueError(f"n is required with kind {self.kind!r}")
            if not self.parameters:
                raise ValueError(f"kind {self.kind!r} needs at least one parameter")
            if self.kind == "sobol" and self.n & (self.n - 1):
                lo = 1 << (self.n.bit_length() - 1)
                raise ValueError(f"sobol needs n a power of two (got {self.n}; use {lo} or "
                                 f"{2 * lo})")
        elif self.n is not None:
            raise ValueError(f"n is only used with lhs and sobol, not {self.kind!r}")
        elif self.seed is not None:
            raise ValueError(f"seed is only used with lhs and sobol, not {self.kind!r}")
        lengths = {p: len(vals) for p, vals in self.parameters.items()
                   if isinstance(vals, list)}
        if self.kind == "list" and len(set(lengths.values())) > 1:
            raise ValueError("list needs equal-length lists, got "
                             + ", ".join(f"{p}: {k}" for p, k in lengths.items()))
        if self.size > MAX_RUNS:
            raise ValueError(f"the space has {self.size} points, more than {MAX_RUNS}")
        return self

    @property
    def size(self) -> int:
        """Number of runs the space expands into."""
        if self.kind in ("lhs", "sobol"):
            return int(self.n or 0)
        lengths = [len(v) for v in self.parameters.values() if isinstance(v, list)]
        if not lengths:
            return 1
        return lengths[0] if self.kind == "list" else math.prod(lengths)


class StudySpec(_Spec):
    """A parameter study: mesh source, analysis and parameter space."""

    name: str = Field(default="", max_length=200, description="free label")
    mesh: MeshSpec = Field(description="mesh source of every run")
    analysis: AnalysisSpec = Field(description="what every run computes")
    space: SpaceSpec = Field(default_factory=SpaceSpec, description="the runs' parameters")


# --------------------------------------------------------------------------------------------
# Expansion and chunking
# --------------------------------------------------------------------------------------------


def expand_space(space: SpaceSpec) -> list[dict[str, ParameterValue]]:
    """One ``{path: value}`` per run, in run order. Int fields get rounded samples (lhs, sobol)
    and must be given whole numbers (list, grid). Needs ``space.seed`` for lhs and sobol."""
    paths = list(space.parameters)
    if not paths:
        return [{}]
    if space.kind in ("lhs", "sobol"):
        ranges = [v for v in space.parameters.values() if isinstance(v, Range)]
        assert space.n is not None
        if space.kind == "lhs":
            unit = qmc.LatinHypercube(d=len(paths), rng=space.seed).random(space.n)
        else:
            unit = qmc.Sobol(d=len(paths), scramble=True, rng=space.seed).random_base2(
                int(space.n).bit_length() - 1)
        lows, highs = np.array([r.low for r in ranges]), np.array([r.high for r in ranges])
        rows = [list(row) for row in qmc.scale(unit, lows, highs)]
    else:
        lists = [v for v in space.parameters.values() if isinstance(v, list)]
        rows = ([list(r) for r in zip(*lists, strict=True)] if space.kind == "list"
                else [list(r) for r in itertools.product(*lists)])
    out = []
    for row in rows:
        point: dict[str, ParameterValue] = {}
        for path, value in zip(paths, row, strict=True):
            point[path] = _typed(path, float(value), rounded=space.kind in ("lhs", "sobol"))
        out.append(point)
    return out


def _typed(path: str, value: float, rounded: bool) -> ParameterValue:
    if field_kind(path) == "float":
        return value
    if rounded:
        return round(value)
    if not value.is_integer():
        raise StudySpecError(f"space.parameters.{path}",
                             f"an integer field needs whole numbers, got {value:g}")
    return int(value)


@dataclass(frozen=True)
class Chunk:
    """One task's share of a run: sweep points of one direction, in sweep order."""

    direction: str
    points: tuple[int, ...]


def directions(analysis: AnalysisSpec) -> tuple[str, ...]:
    """RunPoint directions of the analysis: ``independent``, ``up``/``down`` or ``lti``."""
    if analysis.kind == "lti":
        return ("lti",)
    if analysis.kind == "modes" or analysis.sweep is None:
        return ()
    if analysis.sweep.mode == "independent":
        return ("independent",)
    return ("up", "down") if analysis.sweep.direction == "both" else (analysis.sweep.direction,)


def chunk_plan(analysis: AnalysisSpec, chunk_points: int) -> list[Chunk]:
    """The chunks of a run, in execution order. Modes and LTI runs are one chunk; an NLTV
    sweep is cut into chunks of ``chunk_points`` per direction (``down`` runs from the top;
    point indices always count ascending frequency)."""
    if analysis.kind == "modes" or analysis.sweep is None:
        return [Chunk("modes", ())]
    n = analysis.sweep.n
    if analysis.kind == "lti":
        return [Chunk("lti", tuple(range(n)))]
    plan = []
    for direction in directions(analysis):
        order = list(range(n - 1, -1, -1)) if direction == "down" else list(range(n))
        for k in range(0, n, chunk_points):
            plan.append(Chunk(direction, tuple(order[k:k + chunk_points])))
    return plan


def points_total(analysis: AnalysisSpec) -> int:
    n = analysis.sweep.n if analysis.sweep is not None else 0
    return n * len(directions(analysis))


# --------------------------------------------------------------------------------------------
# Run and study state (shared by the API, the jobs and the reaper)
# --------------------------------------------------------------------------------------------


def utcnow() -> datetime:
    return datetime.now(UTC)


def lock_study(session: Session, study_id: uuid.UUID) -> models.Study | None:
    """The study row, locked for this transaction (always before its runs), refreshed."""
    query = select(models.Study).where(models.Study.id == study_id).with_for_update()
    return session.scalars(query.execution_options(populate_existing=True)).one_or_none()


def lock_run(session: Session, run_id: uuid.UUID) -> models.Run | None:
    """The run row, locked for this transaction (after its study), refreshed."""
    query = select(models.Run).where(models.Run.id == run_id).with_for_update()
    return session.scalars(query.execution_options(populate_existing=True)).one_or_none()


def checkpoint(run: models.Run) -> dict[str, Any]:
    """A copy of the run's checkpoint (assign a new dict back: JSON columns track assignment)."""
    return dict(run.checkpoint or {})


def add_chunk_message(session: Session, run: models.Run, chunk: int) -> models.OutboxMessage:
    """Queue chunk ``chunk`` of ``run`` at its current generation (dispatched after commit)."""
    generation = int(checkpoint(run).get("generation", 1))
    message = models.OutboxMessage(
        task=RUN_CHUNK_TASK,
        payload={"run_id": str(run.id), "chunk": chunk, "attempt": generation})
    session.add(message)
    return message


def end_run(session: Session, study: models.Study, run: models.Run, state: str,
            error: str = "") -> None:
    """Move ``run`` to the terminal ``state`` (lease released) and settle its study."""
    cp = checkpoint(run)
    cp["lease"] = None
    run.checkpoint = cp
    run.state, run.error, run.finished_at = state, error, utcnow()
    session.flush()
    settle_study(session, study)


def requeue_run(session: Session, study: models.Study, run: models.Run, reason: str,
                max_attempts: int) -> bool:
    """After a lost worker: a new attempt from the checkpoint (True), or ``failed_resource``
    once ``max_attempts`` executions have started (False)."""
    if run.attempts >= max_attempts:
        end_run(session, study, run, "failed_resource",
                f"{reason}; {run.attempts} attempts started, max_attempts={max_attempts} "
                f"(killed or out of memory?)")
        return False
    cp = checkpoint(run)
    cp["lease"] = None
    cp["generation"] = int(cp.get("generation", 1)) + 1
    run.checkpoint = cp
    run.attempts += 1
    run.heartbeat_at = utcnow()
    run.error = reason
    return True


def settle_study(session: Session, study: models.Study) -> str:
    """Move a study whose runs are all terminal to cancelled / completed / failed (the study
    row must be locked by this transaction); its state either way."""
    session.flush()
    counts = _state_counts(session, study.id)
    live = counts.get("queued", 0) + counts.get("running", 0)
    if live == 0 and study.state not in ("completed", "failed", "cancelled"):
        if study.cancel_requested:
            study.state = "cancelled"
        elif counts.get("succeeded", 0) == study.n_runs:
            study.state = "completed"
        else:
            study.state = "failed"
        study.finished = utcnow()
    elif live and counts.get("running", 0) and study.state == "queued":
        study.state = "running"
    return study.state


def _state_counts(session: Session, study_id: uuid.UUID) -> dict[str, int]:
    rows = session.execute(select(models.Run.state, func.count()).where(
        models.Run.study_id == study_id).group_by(models.Run.state)).all()
    return {state: int(n) for state, n in rows}


# --------------------------------------------------------------------------------------------
# The API's entry points
# --------------------------------------------------------------------------------------------


def _base_body(design: models.Design) -> dict[str, Any]:
    body: dict[str, Any] = parse_design(design.body).model_dump(mode="json")
    return body


def validate_study(session: Session, *, project_id: uuid.UUID, design: models.Design,
                   spec: StudySpec) -> tuple[StudySpec, list[dict[str, ParameterValue]]]:
    """The spec (seed drawn if it was left out) and every run's parameters, each variant
    checked; :class:`StudySpecError` naming the field and the reason. Writes nothing."""
    if design.project_id != project_id:
        raise StudySpecError("design_id", f"no design {design.id} in this project")
    if spec.space.kind in ("lhs", "sobol") and spec.space.seed is None:
        seed = int(np.random.default_rng().integers(2**31))
        spec = spec.model_copy(update={"space": spec.space.model_copy(update={"seed": seed})})
    mesh = spec.mesh
    if mesh.kind == "ltca":
        dataset = session.get(models.LtcaDataset, mesh.ltca_dataset_id)
        if dataset is None or dataset.project_id != project_id:
            raise StudySpecError("mesh.ltca_dataset_id",
                                 f"no LTCA dataset {mesh.ltca_dataset_id} in this project")
    base = _base_body(design)
    if mesh.kind == "constant" and base.get("mesh_constant") is None:
        raise StudySpecError("mesh.kind", "'constant' needs the design's mesh_constant block")
    points = expand_space(spec.space)
    for i, parameters in enumerate(points):
        try:
            apply_parameters(base, parameters)
        except SolverInputError as exc:
            shown = ", ".join(f"{p}={v:g}" for p, v in parameters.items())
            raise StudySpecError(f"space (run {i}: {shown})", str(exc)) from None
    return spec, points


def submit_study(session: Session, *, project_id: uuid.UUID, design: models.Design,
                 spec: StudySpec, idempotency_key: str | None = None,
                 chunk_points: int | None = None) -> models.Study:
    """Add a study, its runs and their outbox messages; flushes, never commits.

    Everything is validated before the first row is added. The same ``idempotency_key`` in a
    project returns the existing study (also under a concurrent duplicate: the unique
    constraint decides, inside a savepoint). ``chunk_points`` (default
    ``Settings().sweep_chunk_points``) fixes the run's chunking for every worker.
    """
    if idempotency_key is not None:
        existing = _by_key(session, project_id, idempotency_key)
        if existing is not None:
            return existing
    spec, points = validate_study(session, project_id=project_id, design=design, spec=spec)
    if chunk_points is None:
        from service.settings import Settings

        chunk_points = Settings().sweep_chunk_points
    n_chunks = len(chunk_plan(spec.analysis, chunk_points))
    n_points = points_total(spec.analysis)
    study = models.Study(id=uuid.uuid4(), project_id=project_id, design_id=design.id,
                         name=spec.name, idempotency_key=idempotency_key,
                         spec=spec.model_dump(mode="json"), state="queued", n_runs=len(points))
    try:
        with session.begin_nested():
            session.add(study)
            session.flush()
    except IntegrityError:
        existing = _by_key(session, project_id, idempotency_key) if idempotency_key else None
        if existing is None:
            raise
        return existing
    for i, parameters in enumerate(points):
        run = models.Run(id=uuid.uuid4(), study_id=study.id, index=i, parameters=parameters,
                         state="queued", attempts=0, chunks_total=n_chunks, chunks_done=0,
                         points_total=n_points, points_done=0,
                         checkpoint={"chunk_points": chunk_points, "generation": 1,
                                     "states": {}, "lease": None})
        session.add(run)
        add_chunk_message(session, run, 0)
    session.flush()
    return study


def _by_key(session: Session, project_id: uuid.UUID, key: str) -> models.Study | None:
    return session.scalars(select(models.Study).where(
        models.Study.project_id == project_id, models.Study.idempotency_key == key)).one_or_none()


def study_progress(session: Session, study: models.Study) -> dict[str, int]:
    """Runs per state (every state, zeros included) and points and chunks done / total."""
    out = dict.fromkeys(models.RUN_STATES, 0)
    out.update(_state_counts(session, study.id))
    sums = session.execute(select(
        func.coalesce(func.sum(models.Run.points_done), 0),
        func.coalesce(func.sum(models.Run.points_total), 0),
        func.coalesce(func.sum(models.Run.chunks_done), 0),
        func.coalesce(func.sum(models.Run.chunks_total), 0),
    ).where(models.Run.study_id == study.id)).one()
    out["points_done"], out["points_total"] = int(sums[0]), int(sums[1])
    out["chunks_done"], out["chunks_total"] = int(sums[2]), int(sums[3])
    out["runs_total"] = study.n_runs
    return out


def cancel_study(session: Session, study: models.Study) -> None:
    """Request cancellation: queued runs become cancelled now, running runs stop at their next
    chunk boundary; the study is cancelled once no run is live. Flushes, never commits."""
    locked = lock_study(session, study.id)
    if locked is None or locked.state in ("completed", "failed", "cancelled"):
        return
    locked.cancel_requested = True
    session.execute(update(models.Run).where(
        models.Run.study_id == locked.id, models.Run.state == "queued",
    ).values(state="cancelled", finished_at=utcnow()).execution_options(
        synchronize_session=False))
    settle_study(session, locked)
    session.flush()


def resubmit_failed(session: Session, study: models.Study) -> int:
    """Queue the failed and failed_resource runs again (attempts reset, resuming from their
    checkpoints) with new outbox messages; the study runs again. A study whose cancellation
    was requested is left alone (0). Flushes, never commits."""
    locked = lock_study(session, study.id)
    if locked is None or locked.cancel_requested:
        return 0
    runs = session.scalars(select(models.Run).where(
        models.Run.study_id == locked.id, models.Run.state.in_(("failed", "failed_resource")),
    ).order_by(models.Run.index).with_for_update().execution_options(
        populate_existing=True)).all()
    for run in runs:
        cp = checkpoint(run)
        cp["lease"] = None
        cp["generation"] = int(cp.get("generation", 1)) + 1
        run.checkpoint = cp
        run.state, run.attempts, run.error, run.finished_at = "queued", 0, "", None
        add_chunk_message(session, run, run.chunks_done)
    if runs:
        locked.state, locked.finished = "running", None
    session.flush()
    return len(runs)


def spec_error_text(err: ValidationError) -> str:
    """A pydantic error of a StudySpec as ``field.path: reason`` lines."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"{loc}: {msg}" if loc else msg)
    return "\n".join(lines)
