"""Parameter studies: a specification expanded into runs, the runs cut into chunks.

:func:`submit_study` expands the space of a :class:`~service.study_spec.StudySpec`
(:func:`expand_space`, by the space's method of :mod:`service.doe`), validates every design
variant *before* writing anything, and adds the study, one run per parameter point and one
outbox message per run (sent by :func:`service.outbox.dispatch_pending` after the caller
commits), with each run's numeric parameters as ``run_parameters`` rows (filterable). A run
is computed in chunks (:func:`chunk_plan`): a few sweep points each, so a long sweep is
resumable and its progress visible. What happens to a study and its runs
afterwards (claims, ends, cancellation, resubmission) is :mod:`service.lifecycle`.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from typing import Literal

import numpy as np
from sqlalchemy.orm import Session

from service import repository, reuse
from service.db import models
from service.design_paths import FieldPathError, ParameterValue, field_kind, with_parameters
from service.doe import DOE_METHODS
from service.kpis import parameter_rows
from service.lifecycle import (
    LIVE_RUN_STATES,
    RunState,
    StudyState,
    lock_run_and_study,
    settle_study,
)
from service.outbox import enqueue_chunk
from service.settings import Settings
from service.study_spec import AnalysisSpec, SpaceSpec, StudySpec, StudySpecError
from solver.design import Design, parse_design
from solver.errors import SolverInputError
from solver.ltca.format import loads
from solver.mesh_params import MeshTable
from solver.mesh_source import resolve_mesh
from solver.vocabulary import PointDirection

# --------------------------------------------------------------------------------------------
# Expansion and chunking
# --------------------------------------------------------------------------------------------


def expand_space(space: SpaceSpec) -> list[dict[str, ParameterValue]]:
    """One ``{path: value}`` per run, in run order. Int fields get rounded samples (sampled
    methods) and must be given whole numbers (listed methods). A sampled space needs its
    ``seed``."""
    paths = list(space.parameters)
    if not paths:
        return [{}]
    method = DOE_METHODS[space.kind]
    rows = method.sample(space)
    return [{path: _typed(path, float(value), rounded=method.sampled)
             for path, value in zip(paths, row, strict=True)} for row in rows]


def _typed(path: str, value: float, rounded: bool) -> ParameterValue:
    if field_kind(path) == "float":
        return value
    if rounded:
        return round(value)
    if not value.is_integer():
        raise StudySpecError(f"space.parameters.{path}",
                             f"an integer field needs whole numbers, got {value:g}")
    return int(value)


#: The direction of a chunk: its operating points' direction, or ``modes`` (no points).
ChunkDirection = Literal[PointDirection, "modes"]


@dataclass(frozen=True)
class Chunk:
    """One task's share of a run: sweep points of one direction, in sweep order."""

    direction: ChunkDirection
    points: tuple[int, ...]


def directions(analysis: AnalysisSpec) -> tuple[PointDirection, ...]:
    """Directions of the analysis's operating points: ``independent``, ``up``/``down`` or
    ``lti`` (none for modes)."""
    if analysis.kind == "lti":
        return ("lti",)
    if analysis.kind == "modes" or analysis.sweep is None:
        return ()
    if analysis.sweep.mode == "independent":
        return ("independent",)
    if analysis.sweep.direction == "both":
        return ("up", "down")
    return (analysis.sweep.direction,)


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
    """Operating points of one run, over all its directions."""
    n = analysis.sweep.n if analysis.sweep is not None else 0
    return n * len(directions(analysis))


# --------------------------------------------------------------------------------------------
# The API's entry points
# --------------------------------------------------------------------------------------------


def validate_study(session: Session, *, project_id: uuid.UUID, design: models.Design,
                   spec: StudySpec) -> tuple[StudySpec, list[dict[str, ParameterValue]]]:
    """The spec (seed drawn if it was left out) and every run's parameters, each variant
    checked; :class:`StudySpecError` naming the field and the reason. Writes nothing."""
    if design.project_id != project_id:
        raise StudySpecError("design_id", f"no design {design.id} in this project")
    if DOE_METHODS[spec.space.kind].sampled and spec.space.seed is None:
        seed = int(np.random.default_rng().integers(2**31))
        spec = spec.model_copy(update={"space": spec.space.model_copy(update={"seed": seed})})
    mesh = spec.mesh
    if mesh.kind == "ltca":
        dataset = session.get(models.LtcaDataset, mesh.ltca_dataset_id)
        if dataset is None or dataset.project_id != project_id:
            raise StudySpecError("mesh.ltca_dataset_id",
                                 f"no LTCA dataset {mesh.ltca_dataset_id} in this project")
    base = parse_design(design.body)
    if mesh.kind == "constant" and base.mesh_constant is None:
        raise StudySpecError("mesh.kind", "'constant' needs the design's mesh_constant block")
    points = expand_space(spec.space)
    for i, parameters in enumerate(points):
        variant_of(base, parameters, run_index=i)
    return spec, points


def variant_of(base: Design, parameters: dict[str, ParameterValue],
               run_index: int | None = None) -> Design:
    """The design of a run: ``base`` with the run's parameters set.

    Raises
    ------
    StudySpecError
        At ``space.parameters.<path>`` for a path the design cannot take, or at
        ``space (run <i>: <path>=<value>, …)`` for an invalid variant.
    """
    try:
        return with_parameters(base, parameters)
    except FieldPathError as exc:
        raise StudySpecError(f"space.parameters.{exc.path}", exc.msg) from None
    except SolverInputError as exc:
        shown = ", ".join(f"{p}={v:g}" for p, v in parameters.items())
        where = f"run {run_index}: {shown}" if run_index is not None else shown
        raise StudySpecError(f"space ({where})", str(exc)) from None


def submit_study(session: Session, *, project_id: uuid.UUID, design: models.Design,
                 spec: StudySpec, idempotency_key: str | None = None,
                 chunk_points: int | None = None,
                 parent_id: uuid.UUID | None = None) -> models.Study:
    """Add a study, its runs and their outbox messages; flushes, never commits.

    Everything is validated before the first row is added. ``idempotency_key`` is recorded on
    the study (one study per key and project: a second one is an IntegrityError); replaying a
    request that carried it is :mod:`service.idempotency`'s. ``chunk_points`` (default
    ``Settings().sweep_chunk_points``) fixes the run's chunking for every worker.
    ``parent_id``: the study this one is derived from.

    Every run gets its :func:`service.reuse.content_key`. Unless ``spec.reuse`` is false, a
    run whose key equals a succeeded run's in the project is born succeeded with a copy of
    its results (``reused_from``), and one whose key equals a run still being computed waits
    for it, undispatched (:mod:`service.reuse`); the others get their first chunk's message.
    """
    spec, points = validate_study(session, project_id=project_id, design=design, spec=spec)
    if chunk_points is None:
        chunk_points = Settings().sweep_chunk_points
    n_chunks = len(chunk_plan(spec.analysis, chunk_points))
    n_points = points_total(spec.analysis)
    study = models.Study(id=uuid.uuid4(), project_id=project_id, design_id=design.id,
                         name=spec.name, idempotency_key=idempotency_key,
                         spec=spec.model_dump(mode="json"), state=StudyState.queued,
                         n_runs=len(points), parent_id=parent_id)
    session.add(study)
    session.flush()
    keys = run_keys(session, design, spec, points)
    done, live = reuse.find_sources(session, project_id, keys) if spec.reuse else ({}, {})
    first: dict[str, uuid.UUID] = {}  # this study's first run of each key, computed once
    for i, (parameters, key) in enumerate(zip(points, keys, strict=True)):
        run = models.Run(id=uuid.uuid4(), study_id=study.id, index=i, parameters=parameters,
                         state=RunState.queued, attempts=0, generation=1, lease=None,
                         chunks_total=n_chunks, chunks_done=0, points_total=n_points,
                         points_done=0, checkpoint={"chunk_points": chunk_points, "states": {}},
                         content_key=key)
        session.add(run)
        session.add_all(parameter_rows(run))
        session.flush()
        if not (spec.reuse and _reused(session, run, done.get(key), live.get(key),
                                       first.get(key))):
            enqueue_chunk(session, run, 0)
        first.setdefault(key, run.id)
    session.flush()
    settle_study(session, study)
    return study


def run_keys(session: Session, design: models.Design, spec: StudySpec,
             points: list[dict[str, ParameterValue]], version: str | None = None) -> list[str]:
    """The :func:`service.reuse.content_key` of each run of ``points`` (``version``: the
    solver version, default the installed one)."""
    dataset_hash = None
    if spec.mesh.kind == "ltca":
        dataset = session.get_one(models.LtcaDataset, spec.mesh.ltca_dataset_id)
        dataset_hash = dataset.content_hash
    base = parse_design(design.body)
    return [reuse.content_key(variant=variant_of(base, parameters), mesh=spec.mesh,
                              analysis=spec.analysis, ltca_content_hash=dataset_hash,
                              version=version) for parameters in points]


def _reused(session: Session, run: models.Run, done: uuid.UUID | None,
            live: uuid.UUID | None, sibling: uuid.UUID | None) -> bool:
    """Give the new ``run`` the results of the succeeded run ``done``, or make it wait for the
    live run ``live`` of another study (locked, so it cannot end unseen by this transaction)
    or for ``sibling``, the first run of its own study with its key; False when it must be
    computed."""
    if done is not None:
        reuse.copy_results(session, session.get_one(models.Run, done), run)
        return True
    if live is None:
        if sibling is None:
            return False
        reuse.mark_waiting(run, sibling)  # committed with it: cannot end unseen
        return True
    locked = lock_run_and_study(session, live)
    source = locked[1] if locked is not None else None
    if source is not None and source.state == RunState.succeeded:
        reuse.copy_results(session, source, run)
        return True
    if source is None or source.state not in LIVE_RUN_STATES or reuse.is_waiting(source):
        return _reused(session, run, None, None, sibling)  # it ended: the sibling computes
    reuse.mark_waiting(run, live)
    return True


# --------------------------------------------------------------------------------------------
# A run's mesh, for display
# --------------------------------------------------------------------------------------------


def mesh_tables(session: Session, study: models.Study,
                parameters: dict[str, ParameterValue] | None = None
                ) -> tuple[MeshTable, MeshTable]:
    """The single- and multi-point mesh tables of ``study``'s design with ``parameters`` set
    (None: the base design), from the study's mesh source at its torque, as a run
    synthesizes them (:func:`solver.mesh_source.resolve_mesh`; milliseconds).

    Raises
    ------
    StudySpecError
        At ``spec.mesh`` when the mesh source has no roll-angle table (the design's constant
        mesh) or its LTCA dataset is gone; at ``space (…)`` for a variant the design cannot
        take.
    SolverInputError
        When the data cannot give the mesh (no load case at the torque, …).
    """
    spec = StudySpec.model_validate(study.spec)
    if spec.mesh.kind not in ("builtin", "ltca"):
        raise StudySpecError("spec.mesh", f"mesh source {spec.mesh.kind!r} has no roll-angle "
                                          "table")
    design = parse_design(session.get_one(models.Design, study.design_id).body)
    if parameters:
        design = variant_of(design, parameters)
    data = None
    if spec.mesh.kind == "ltca":
        dataset = session.get(models.LtcaDataset, spec.mesh.ltca_dataset_id)
        if dataset is None:
            raise StudySpecError("spec.mesh", "the study's LTCA dataset has been deleted")
        data = loads(repository.ltca_text(session=session, dataset=dataset), design)
    single, multi = (resolve_mesh(design, spec.mesh.kind, ltca=data, model=model,
                                  torque=spec.mesh.torque).table
                     for model in ("single", "multi"))
    assert single is not None and multi is not None  # builtin and ltca meshes are tables
    return single, multi
