"""Persistence functions of the API: keyword-only, take a session, flush but never commit.

Each returns ORM objects (or None where nothing matches) and filters on the caller's project,
so a route cannot forget the isolation between projects: resources of another project are
simply not found. Creation functions that deduplicate by content hash are race-safe: they
insert inside a SAVEPOINT and, when the unique constraint fires because a concurrent request
inserted the same content first, re-read that row.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt
from sqlalchemy import ColumnElement, Float, Select, and_, cast, exists, func, literal, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, defer

from service.db.arrays import load_array, store_array
from service.db.models import (
    ArrayBlob,
    Design,
    LtcaDataset,
    MeshParameters,
    Run,
    RunPoint,
    Study,
    ToothHistory,
)
from service.jsonsafe import json_safe
from service.reports import ltca_load_cases, mesh_rows
from service.schemas.results import POINT_NUMERIC_COLUMNS, PointFilter
from solver.design import Design as DesignModel
from solver.ltca.data import LtcaData
from solver.mesh_params import MeshTable
from solver.synthesis import SynthesisOptions

T = TypeVar("T")


def _count(session: Session, query: Select[*tuple[Any, ...]]) -> int:
    return int(session.scalar(select(func.count()).select_from(query.order_by(None).subquery()))
               or 0)


def _insert_or_get(session: Session, add: Callable[[], T], get: Callable[[], T | None]
                   ) -> tuple[T, bool]:
    """``add()`` in a SAVEPOINT; on a unique-constraint race, the row ``get()`` finds instead."""
    try:
        with session.begin_nested():
            row = add()
    except IntegrityError:
        existing = get()
        if existing is None:
            raise
        return existing, False
    return row, True


# --------------------------------------------------------------------------------------------
# Designs
# --------------------------------------------------------------------------------------------


def canonical_design_json(design: DesignModel) -> str:
    """The canonical text of a validated design: defaults filled in, keys sorted, floats as
    ``repr`` (shortest round-trip form), no whitespace. Equal designs give equal text."""
    return json.dumps(design.model_dump(mode="json"), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=False, allow_nan=False)


def design_hash(design: DesignModel) -> str:
    """SHA-256 (hex) of :func:`canonical_design_json`."""
    return hashlib.sha256(canonical_design_json(design).encode("utf-8")).hexdigest()


def _design_by_hash(session: Session, project_id: uuid.UUID, content_hash: str) -> Design | None:
    query = select(Design).where(Design.project_id == project_id,
                                 Design.content_hash == content_hash)
    return session.scalars(query).one_or_none()


def get_or_create_design(*, session: Session, project_id: uuid.UUID, design: DesignModel
                         ) -> tuple[Design, bool]:
    """The project's design with this content, created if new; ``(row, created)``."""
    content_hash = design_hash(design)
    existing = _design_by_hash(session, project_id, content_hash)
    if existing is not None:
        return existing, False

    def add() -> Design:
        row = Design(project_id=project_id, name=design.name, content_hash=content_hash,
                     body=design.model_dump(mode="json"))
        session.add(row)
        session.flush()
        return row

    return _insert_or_get(session, add, lambda: _design_by_hash(session, project_id, content_hash))


def get_design(*, session: Session, project_id: uuid.UUID, design_id: uuid.UUID) -> Design | None:
    row = session.get(Design, design_id)
    return row if row is not None and row.project_id == project_id else None


def list_designs(*, session: Session, project_id: uuid.UUID, limit: int, offset: int
                 ) -> tuple[Sequence[Design], int]:
    """A page of the project's designs, newest first, and the total count; the bodies are not
    loaded (a list shows summaries)."""
    query = select(Design).where(Design.project_id == project_id)
    page = (query.options(defer(Design.body, raiseload=True))
            .order_by(Design.created.desc(), Design.id).limit(limit).offset(offset))
    return session.scalars(page).all(), _count(session, query)


# --------------------------------------------------------------------------------------------
# LTCA datasets and mesh parameters
# --------------------------------------------------------------------------------------------


def ltca_summary(data: LtcaData) -> dict[str, Any]:
    """What a dataset holds: torques (N·m), roll angles and cells per load case, pair labels."""
    pairs = np.unique(np.concatenate([lc.pairs for lc in data.load_cases]))
    return {
        "torques": [lc.pinion_torque for lc in data.load_cases],
        "n_roll": [lc.n_roll for lc in data.load_cases],
        "pairs": [int(p) for p in pairs],
        "cells": sum(len(lc.cells) for lc in data.load_cases),
        "load_cases": ltca_load_cases(data),
    }


def _ltca_by_hash(session: Session, project_id: uuid.UUID, design_id: uuid.UUID,
                  content_hash: str) -> LtcaDataset | None:
    query = select(LtcaDataset).where(LtcaDataset.project_id == project_id,
                                      LtcaDataset.design_id == design_id,
                                      LtcaDataset.content_hash == content_hash)
    return session.scalars(query).one_or_none()


def get_or_create_ltca_dataset(
    *,
    session: Session,
    design: Design,
    raw: bytes,
    data: LtcaData,
    file_format: str,
    source_tool: str,
    source_version: str,
    notes: str,
) -> tuple[LtcaDataset, bool]:
    """The design's dataset with these exact bytes, created if new; ``(row, created)``.

    ``raw`` is stored as a uint8 array blob; ``data`` (already validated against the design)
    gives the summary. A re-upload of the same bytes returns the first upload unchanged.
    """
    content_hash = hashlib.sha256(raw).hexdigest()

    def get() -> LtcaDataset | None:
        return _ltca_by_hash(session, design.project_id, design.id, content_hash)

    existing = get()
    if existing is not None:
        return existing, False

    def add() -> LtcaDataset:
        blob = store_array(session, np.frombuffer(raw, dtype=np.uint8), units="bytes")
        row = LtcaDataset(project_id=design.project_id, design_id=design.id,
                          content_hash=content_hash, file_format=file_format,
                          source_tool=source_tool, source_version=source_version, notes=notes,
                          size_bytes=len(raw), summary=ltca_summary(data), raw_blob_id=blob.id)
        session.add(row)
        session.flush()
        return row

    return _insert_or_get(session, add, get)


def get_ltca_dataset(*, session: Session, project_id: uuid.UUID, dataset_id: uuid.UUID
                     ) -> LtcaDataset | None:
    row = session.get(LtcaDataset, dataset_id)
    return row if row is not None and row.project_id == project_id else None


def list_ltca_datasets(*, session: Session, design: Design, limit: int, offset: int
                       ) -> tuple[Sequence[LtcaDataset], int]:
    """A page of a design's datasets, newest first, and the total count."""
    query = select(LtcaDataset).where(LtcaDataset.project_id == design.project_id,
                                      LtcaDataset.design_id == design.id)
    page = query.order_by(LtcaDataset.created.desc(), LtcaDataset.id).limit(limit).offset(offset)
    return session.scalars(page).all(), _count(session, query)


def ltca_text(*, session: Session, dataset: LtcaDataset) -> str:
    """The uploaded file of ``dataset`` as text (its checksum verified on read)."""
    blob = session.get_one(ArrayBlob, dataset.raw_blob_id)
    return load_array(blob).tobytes().decode("utf-8")


def synthesis_options_hash(options: SynthesisOptions) -> str:
    """SHA-256 (hex) of the options as sorted JSON: part of the mesh-parameter cache key."""
    text = json.dumps(asdict(options), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def mesh_parameters_body(table: MeshTable) -> dict[str, Any]:
    """The cached (and returned) form of a mesh table: model, torque (N·m), contact ratio,
    options, per-interface rows (``mesh_rows``) and per-roll arrays; JSON-safe."""
    per_roll = {name: getattr(table, name) for name in (
        "roll_angles", "force", "stiffness", "te_loaded", "te_unloaded", "in_contact",
        "mesh_point", "line_of_action", "dropped_couple", "h_pinion", "h_gear",
        "te_angular_loaded")}
    body: dict[str, Any] = json_safe({
        "model": table.kind, "pinion_torque": table.pinion_torque,
        "contact_ratio": table.contact_ratio, "options": table.options,
        "interfaces": mesh_rows(table), "per_roll": per_roll})
    return body


def _mesh_parameters(session: Session, dataset_id: uuid.UUID, model: str, pinion_torque: float,
                     options_hash: str) -> MeshParameters | None:
    query = select(MeshParameters).where(MeshParameters.dataset_id == dataset_id,
                                         MeshParameters.model == model,
                                         MeshParameters.pinion_torque == pinion_torque,
                                         MeshParameters.options_hash == options_hash)
    return session.scalars(query).one_or_none()


def get_mesh_parameters(*, session: Session, dataset_id: uuid.UUID, model: str,
                        pinion_torque: float, options_hash: str) -> MeshParameters | None:
    """Cached mesh parameters of a dataset's load case at exactly ``pinion_torque`` (N·m)."""
    return _mesh_parameters(session, dataset_id, model, pinion_torque, options_hash)


def save_mesh_parameters(*, session: Session, dataset_id: uuid.UUID, model: str,
                         pinion_torque: float, options_hash: str, body: dict[str, Any]
                         ) -> MeshParameters:
    """Cache synthesized mesh parameters (the existing row if another request cached them)."""

    def add() -> MeshParameters:
        row = MeshParameters(dataset_id=dataset_id, model=model, pinion_torque=pinion_torque,
                             options_hash=options_hash, body=body)
        session.add(row)
        session.flush()
        return row

    row, _ = _insert_or_get(session, add, lambda: _mesh_parameters(
        session, dataset_id, model, pinion_torque, options_hash))
    return row


# --------------------------------------------------------------------------------------------
# Studies and runs (read side; submission, cancellation and resubmission are service.studies)
# --------------------------------------------------------------------------------------------


def get_study(*, session: Session, project_id: uuid.UUID, study_id: uuid.UUID) -> Study | None:
    row = session.get(Study, study_id)
    return row if row is not None and row.project_id == project_id else None


def list_studies(*, session: Session, project_id: uuid.UUID, limit: int, offset: int
                 ) -> tuple[Sequence[Study], int]:
    """A page of the project's studies, newest first, and the total count."""
    query = select(Study).where(Study.project_id == project_id)
    page = query.order_by(Study.created.desc(), Study.id).limit(limit).offset(offset)
    return session.scalars(page).all(), _count(session, query)


def get_run(*, session: Session, project_id: uuid.UUID, run_id: uuid.UUID) -> Run | None:
    query = (select(Run).join(Study, Run.study_id == Study.id)
             .where(Run.id == run_id, Study.project_id == project_id))
    return session.scalars(query).one_or_none()


def point_condition(point_filter: PointFilter, dialect: str) -> ColumnElement[bool]:
    """SQL for one filter on ``run_points``; NaN never matches, on either database.

    (SQLite cannot store NaN at all; PostgreSQL orders NaN above every number, so a bare
    ``x > 2e-6`` would match it there.)
    """
    column = getattr(RunPoint, point_filter.column)
    value = point_filter.value
    ops: dict[str, Callable[[Any, Any], ColumnElement[bool]]] = {
        ">": lambda c, v: c > v, ">=": lambda c, v: c >= v, "<": lambda c, v: c < v,
        "<=": lambda c, v: c <= v, "=": lambda c, v: c == v, "!=": lambda c, v: c != v}
    condition = ops[point_filter.op](column, value)
    if dialect == "postgresql" and point_filter.column in POINT_NUMERIC_COLUMNS:
        condition = and_(condition, column != cast(literal("NaN"), Float))
    return condition


def _dialect(session: Session) -> str:
    return session.get_bind().dialect.name


def list_runs(*, session: Session, study: Study, state: str | None = None,
              any_point: Sequence[PointFilter] = (), limit: int, offset: int
              ) -> tuple[Sequence[Run], int]:
    """A page of a study's runs in index order, and the total count.

    ``any_point``: only runs with at least one point satisfying all these filters.
    """
    query = select(Run).where(Run.study_id == study.id)
    if state is not None:
        query = query.where(Run.state == state)
    if any_point:
        dialect = _dialect(session)
        query = query.where(exists().where(
            RunPoint.run_id == Run.id, *(point_condition(f, dialect) for f in any_point)))
    page = query.order_by(Run.index).limit(limit).offset(offset)
    return session.scalars(page).all(), _count(session, query)


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------


def list_run_points(*, session: Session, run: Run, limit: int, offset: int
                    ) -> tuple[Sequence[RunPoint], int]:
    """A page of a run's summary table, by direction then point index."""
    query = select(RunPoint).where(RunPoint.run_id == run.id)
    page = query.order_by(RunPoint.direction, RunPoint.point_index).limit(limit).offset(offset)
    return session.scalars(page).all(), _count(session, query)


def list_study_points(*, session: Session, study: Study, filters: Sequence[PointFilter] = (),
                      limit: int, offset: int) -> tuple[list[tuple[RunPoint, Run]], int]:
    """A page of the summary-table rows of all runs of a study matching every filter."""
    dialect = _dialect(session)
    query = (select(RunPoint, Run).join(Run, RunPoint.run_id == Run.id)
             .where(Run.study_id == study.id, *(point_condition(f, dialect) for f in filters)))
    page = (query.order_by(Run.index, RunPoint.direction, RunPoint.point_index)
            .limit(limit).offset(offset))
    rows = [(p, r) for p, r in session.execute(page)]
    return rows, _count(session, query)


#: Columns of a summary-table row as the API returns them, in order (``RunPointRead``).
POINT_ROW_COLUMNS = ("run_id", "direction", "point_index", "mesh_frequency_hz", "status",
                     "period", "dte_rms", "dte_peak_to_peak", "angular_dte_rms",
                     "angular_dte_peak_to_peak", "mean_force", "dynamic_force_rms",
                     "dynamic_force_peak_to_peak", "dynamic_factor", "max_pair_force", "regime",
                     "separation_fraction")


def _point_columns(extra: bool) -> list[Any]:
    return [getattr(RunPoint, c) for c in POINT_ROW_COLUMNS] + ([RunPoint.extra] if extra else [])


def run_point_rows(*, session: Session, run: Run, limit: int, offset: int, extra: bool
                   ) -> tuple[list[dict[str, Any]], int]:
    """A page of a run's summary table as plain dicts (columns of :data:`POINT_ROW_COLUMNS`,
    and ``extra`` if asked): no ORM objects, for the hot read path."""
    names = (*POINT_ROW_COLUMNS, "extra") if extra else POINT_ROW_COLUMNS
    query = select(*_point_columns(extra)).where(RunPoint.run_id == run.id)
    page = query.order_by(RunPoint.direction, RunPoint.point_index).limit(limit).offset(offset)
    rows = [dict(zip(names, row, strict=True)) for row in session.execute(page)]
    return rows, _count(session, select(RunPoint.id).where(RunPoint.run_id == run.id))


def study_point_rows(*, session: Session, study: Study, filters: Sequence[PointFilter] = (),
                     limit: int, offset: int, extra: bool) -> tuple[list[dict[str, Any]], int]:
    """A page of :func:`list_study_points` as plain dicts, each with ``run_index`` and
    ``parameters``: the run's id and parameters are read once per run, not once per row."""
    dialect = _dialect(session)
    names = (*POINT_ROW_COLUMNS[1:], "extra") if extra else POINT_ROW_COLUMNS[1:]
    where = (Run.study_id == study.id, *(point_condition(f, dialect) for f in filters))
    query = (select(Run.index, *_point_columns(extra)[1:]).join(Run, RunPoint.run_id == Run.id)
             .where(*where).order_by(Run.index, RunPoint.direction, RunPoint.point_index)
             .limit(limit).offset(offset))
    page = session.execute(query).all()
    runs: dict[int, tuple[uuid.UUID, dict[str, Any]]] = {}
    if page:
        indices = {row[0] for row in page}
        runs = {index: (run_id, params) for index, run_id, params in session.execute(
            select(Run.index, Run.id, Run.parameters).where(
                Run.study_id == study.id, Run.index.in_(indices)))}
    rows = []
    for row in page:
        run_id, params = runs[row[0]]
        item = {"run_id": run_id, **dict(zip(names, row[1:], strict=True))}
        item["run_index"], item["parameters"] = row[0], params
        rows.append(item)
    count_query = select(RunPoint.id).join(Run, RunPoint.run_id == Run.id).where(*where)
    return rows, _count(session, count_query)


def iter_study_points(*, session: Session, study: Study) -> Iterator[tuple[RunPoint, Run]]:
    """Every summary-table row of a study with its run, in run and point order (streamed)."""
    query = (select(RunPoint, Run).join(Run, RunPoint.run_id == Run.id)
             .where(Run.study_id == study.id)
             .order_by(Run.index, RunPoint.direction, RunPoint.point_index)
             .execution_options(yield_per=500))
    yield from session.execute(query)


def list_tooth_histories(*, session: Session, run: Run) -> list[tuple[ToothHistory, int]]:
    """A run's stored tooth histories with their sample counts, by direction, point, pair."""
    query = (select(ToothHistory, ArrayBlob.shape)
             .join(ArrayBlob, ToothHistory.blob_id == ArrayBlob.id)
             .where(ToothHistory.run_id == run.id)
             .order_by(ToothHistory.direction, ToothHistory.point_index, ToothHistory.pair))
    return [(h, int(shape[0])) for h, shape in session.execute(query)]


def get_tooth_history(*, session: Session, run: Run, direction: str, point_index: int,
                      pair: int) -> ToothHistory | None:
    query = select(ToothHistory).where(
        ToothHistory.run_id == run.id, ToothHistory.direction == direction,
        ToothHistory.point_index == point_index, ToothHistory.pair == pair)
    return session.scalars(query).one_or_none()


def tooth_history_array(*, session: Session, history: ToothHistory) -> npt.NDArray[np.float64]:
    """The history's samples, shape (n, 4): time (s), roll angle (rad), force (N),
    quasi-static force (N); checksum verified."""
    blob = session.get_one(ArrayBlob, history.blob_id)
    return np.asarray(load_array(blob), dtype=np.float64).reshape(-1, 4)


def iter_study_tooth_histories(*, session: Session, study: Study
                               ) -> Iterator[tuple[Run, ToothHistory, npt.NDArray[np.float64]]]:
    """Every tooth history of a study with its run and samples (one blob in memory at a time)."""
    query = (select(Run, ToothHistory).join(ToothHistory, ToothHistory.run_id == Run.id)
             .where(Run.study_id == study.id)
             .order_by(Run.index, ToothHistory.direction, ToothHistory.point_index,
                       ToothHistory.pair))
    for run, history in session.execute(query).all():
        yield run, history, tooth_history_array(session=session, history=history)
