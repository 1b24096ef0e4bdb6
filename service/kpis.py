"""Runs' curves and figures of merit from their stored summary tables.

The workers store one summary row per operating point (``run_points``); a sweep's jumps and
hysteresis bands are found again here from those rows with the solver's own rule
(:func:`solver.nltv.jumps_and_bands`), and the scalar figures of merit a study table shows
(maxima and where they occur, contact loss, jumps) are taken from the same curves. SI units.

They are stored once per run, as columns (``run_kpis``, :func:`store_run_kpis`: in the
transaction that ends a run succeeded, and for a run that reuses another's results), with
the least safety factors and the largest damage of the newest succeeded durability analysis
covering the run (:func:`store_durability_kpis`); parameter values are stored as rows at
submission (``run_parameters``, :func:`parameter_rows`). A study's KPI table
(:func:`study_kpi_rows`) filters (:class:`KpiFilter`) and sorts on both in SQL; runs from
before migration 0008 get their rows on the first read (:func:`backfill_study_kpis`).
"""

from __future__ import annotations

import json
import math
import re
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa  # type: ignore[import-untyped]
from sqlalchemy import ColumnElement, Select, and_, exists, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, aliased

from service import repository
from service.db.models import (
    DurabilityAnalysis,
    DurabilityDamage,
    Run,
    RunKpi,
    RunParameter,
    Study,
)
from service.db.session import write_session
from service.export import with_metadata
from service.schemas.results import filter_number
from service.settings import Settings
from solver.nltv import jumps_and_bands

#: The summary columns a curve carries (one list per column, ascending mesh frequency).
CURVE_COLUMNS = ("mesh_frequency_hz", "dte_rms", "dte_peak_to_peak", "dynamic_force_rms",
                 "dynamic_factor", "max_pair_force", "separation_fraction", "status", "regime",
                 "point_index")
#: Sweep directions in display order.
DIRECTION_ORDER = ("independent", "up", "down", "lti")


@dataclass(frozen=True)
class Jump:
    """A jump of a continuation sweep between two neighbouring mesh frequencies (Hz)."""

    direction: str
    from_hz: float
    to_hz: float
    ratio: float


@dataclass(frozen=True)
class RunCurves:
    """A run's summary table per sweep direction, with its jumps and hysteresis bands.

    ``curves[direction][column]`` is a list in ascending mesh frequency (None where a value
    is undefined, e.g. a point that did not converge); ``bands_hz`` are (low, high) Hz.
    """

    curves: dict[str, dict[str, list[Any]]]
    jumps: tuple[Jump, ...] = ()
    bands_hz: tuple[tuple[float, float], ...] = ()

    def as_json(self) -> dict[str, Any]:
        return {"curves": self.curves,
                "jumps": [vars(j) for j in self.jumps],
                "bands_hz": [list(b) for b in self.bands_hz]}


@dataclass(frozen=True)
class RunKpis:
    """Figures of merit of one run (None where the run has no such point).

    Maxima are over every sweep direction; ``*_hz`` is the mesh frequency of the maximum;
    ``contact_loss`` says whether any point lost contact (separation fraction > 0) and
    ``contact_loss_band_hz`` spans those points; ``hysteresis_width_hz`` sums the bands;
    ``points_not_periodic`` counts NLTV points that found no periodic steady state.
    """

    max_dte_rms: float | None = None
    max_dte_rms_hz: float | None = None
    max_dte_peak_to_peak: float | None = None
    max_dte_peak_to_peak_hz: float | None = None
    max_dynamic_force_rms: float | None = None
    max_dynamic_factor: float | None = None
    max_pair_force: float | None = None
    max_separation_fraction: float | None = None
    contact_loss: bool = False
    contact_loss_band_hz: tuple[float, float] | None = None
    jumps: int = 0
    hysteresis_width_hz: float = 0.0
    points: int = 0
    points_not_periodic: int = 0

    def as_json(self) -> dict[str, Any]:
        out = dict(vars(self))
        if self.contact_loss_band_hz is not None:
            out["contact_loss_band_hz"] = list(self.contact_loss_band_hz)
        return out


#: The KPI columns a table of runs shows: (name, label, unit scale, unit).
KPI_COLUMNS: tuple[tuple[str, str, float, str], ...] = (
    ("max_dte_rms", "max DTE RMS", 1e6, "µm"),
    ("max_dte_rms_hz", "max DTE RMS at", 1.0, "Hz"),
    ("max_dte_peak_to_peak", "max DTE p-p", 1e6, "µm"),
    ("max_dynamic_force_rms", "max dyn. force RMS", 1e-3, "kN"),
    ("max_dynamic_factor", "max dyn. factor", 1.0, ""),
    ("max_pair_force", "max tooth-pair force", 1e-3, "kN"),
    ("max_separation_fraction", "max separation", 1.0, ""),
    ("jumps", "jumps", 1.0, ""),
    ("hysteresis_width_hz", "hysteresis", 1.0, "Hz"),
)


def _number(value: Any) -> float | None:
    if value is None:
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def is_continuation(spec: Mapping[str, Any]) -> bool:
    """Whether a study specification's sweep is a continuation (jumps are looked for)."""
    sweep = (spec.get("analysis") or {}).get("sweep") or {}
    return bool(sweep.get("mode") == "continuation")


def study_curves(session: Session, study: Study) -> dict[uuid.UUID, RunCurves]:
    """The curves of every run of ``study`` that has points, by run id (the summary rows are
    read once, as plain rows)."""
    points, _ = repository.study_point_rows(session=session, study=study, limit=2**31 - 1,
                                            offset=0, extra=False)
    by_run: dict[uuid.UUID, list[dict[str, Any]]] = {}
    for p in points:
        by_run.setdefault(p["run_id"], []).append(p)
    continuation = is_continuation(study.spec or {})
    return {run_id: run_curves(rows, continuation=continuation)
            for run_id, rows in by_run.items()}


def run_curves(rows: Iterable[Mapping[str, Any]], *, continuation: bool) -> RunCurves:
    """Curves of one run from its summary rows (any order; each with the
    :data:`CURVE_COLUMNS` and ``direction``); jumps along continuation sweeps and
    hysteresis bands between up and down, by the solver's rule on the DTE RMS."""
    grouped: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        grouped.setdefault(str(row["direction"]), []).append(row)
    order = sorted(grouped, key=lambda d: (DIRECTION_ORDER.index(d)
                                           if d in DIRECTION_ORDER else len(DIRECTION_ORDER), d))
    curves: dict[str, dict[str, list[Any]]] = {}
    for direction in order:
        points = sorted(grouped[direction], key=lambda r: float(r["mesh_frequency_hz"]))
        curves[direction] = {c: [(_number(p[c]) if c not in ("status", "regime") else p[c])
                                 for p in points] for c in CURVE_COLUMNS}
        curves[direction]["point_index"] = [int(p["point_index"]) for p in points]
    jumps: list[Jump] = []
    amplitudes: dict[str, np.ndarray] = {}
    for direction, curve in curves.items():
        amp = np.array([np.nan if v is None else v for v in curve["dte_rms"]], float)
        freqs = np.array(curve["mesh_frequency_hz"], float)
        if direction not in ("up", "down", "independent") or not np.all(np.isfinite(amp)):
            continue
        amplitudes[direction] = amp
        if freqs.size >= 2:  # each sweep's jumps along its own points, even while running
            found, _ = jumps_and_bands(freqs, {direction: amp}, continuation=continuation)
            jumps += [Jump(j.direction, j.from_hz, j.to_hz, j.ratio) for j in found]
    bands: tuple[tuple[float, float], ...] = ()
    if "up" in amplitudes and "down" in amplitudes:
        up_hz = curves["up"]["mesh_frequency_hz"]
        if up_hz == curves["down"]["mesh_frequency_hz"]:  # both complete over the same points
            _, bands = jumps_and_bands(np.array(up_hz, float), amplitudes, continuation=False)
    return RunCurves(curves=curves, jumps=tuple(jumps), bands_hz=bands)


def _argmax(values: Sequence[float | None], freqs: Sequence[float | None]
            ) -> tuple[float | None, float | None]:
    best: tuple[float | None, float | None] = (None, None)
    for v, f in zip(values, freqs, strict=True):
        if v is not None and (best[0] is None or v > best[0]):
            best = (v, f)
    return best


def run_kpis(curves: RunCurves) -> RunKpis:
    """The figures of merit of a run's curves (see :class:`RunKpis`)."""
    def pooled(column: str) -> tuple[list[float | None], list[float | None]]:
        values: list[float | None] = []
        freqs: list[float | None] = []
        for curve in curves.curves.values():
            values += curve[column]
            freqs += curve["mesh_frequency_hz"]
        return values, freqs

    out: dict[str, Any] = {}
    for name, column in (("max_dte_rms", "dte_rms"), ("max_dte_peak_to_peak", "dte_peak_to_peak"),
                         ("max_dynamic_force_rms", "dynamic_force_rms"),
                         ("max_dynamic_factor", "dynamic_factor"),
                         ("max_pair_force", "max_pair_force"),
                         ("max_separation_fraction", "separation_fraction")):
        value, at = _argmax(*pooled(column))
        out[name] = value
        if name in ("max_dte_rms", "max_dte_peak_to_peak"):
            out[name + "_hz"] = at
    separation, freqs = pooled("separation_fraction")
    lost = [f for s, f in zip(separation, freqs, strict=True)
            if s is not None and s > 0 and f is not None]
    statuses = [s for curve in curves.curves.values() for s in curve["status"]]
    return RunKpis(
        **out,
        contact_loss=bool(lost),
        contact_loss_band_hz=(min(lost), max(lost)) if lost else None,
        jumps=len(curves.jumps),
        hysteresis_width_hz=float(sum(hi - lo for lo, hi in curves.bands_hz)),
        points=len(statuses),
        points_not_periodic=sum(s in ("non_periodic", "max_cycles") for s in statuses),
    )


# --------------------------------------------------------------------------------------------
# Stored figures of merit (``run_kpis``) and parameter values (``run_parameters``)
# --------------------------------------------------------------------------------------------

#: The ``run_kpis`` columns of :class:`RunKpis` (the band as its two ends), in table order.
SWEEP_KPIS = ("max_dte_rms", "max_dte_rms_hz", "max_dte_peak_to_peak",
              "max_dte_peak_to_peak_hz", "max_dynamic_force_rms", "max_dynamic_factor",
              "max_pair_force", "max_separation_fraction", "contact_loss", "contact_loss_low_hz",
              "contact_loss_high_hz", "jumps", "hysteresis_width_hz", "points",
              "points_not_periodic")
#: The ``run_kpis`` columns a succeeded durability analysis of the run fills.
DURABILITY_KPIS = ("min_safety_factor_bending", "min_safety_factor_contact",
                   "max_damage_per_block")
#: Every stored KPI column, in table order.
KPI_FIELDS = (*SWEEP_KPIS, *DURABILITY_KPIS)
#: Unit of each stored KPI column (SI; "" for flags, counts and ratios).
KPI_UNITS: dict[str, str] = {
    "max_dte_rms": "m", "max_dte_rms_hz": "Hz", "max_dte_peak_to_peak": "m",
    "max_dte_peak_to_peak_hz": "Hz", "max_dynamic_force_rms": "N", "max_dynamic_factor": "",
    "max_pair_force": "N", "max_separation_fraction": "", "contact_loss": "",
    "contact_loss_low_hz": "Hz", "contact_loss_high_hz": "Hz", "jumps": "",
    "hysteresis_width_hz": "Hz", "points": "", "points_not_periodic": "",
    "min_safety_factor_bending": "", "min_safety_factor_contact": "",
    "max_damage_per_block": "1/block"}
#: Integer and flag KPI columns (the others are floats).
INT_KPIS = frozenset({"jumps", "points", "points_not_periodic"})
BOOL_KPIS = frozenset({"contact_loss"})
#: The durability columns a table of runs adds when some run has them (as KPI_COLUMNS).
DURABILITY_KPI_COLUMNS: tuple[tuple[str, str, float, str], ...] = (
    ("min_safety_factor_bending", "min SF bending", 1.0, ""),
    ("min_safety_factor_contact", "min SF contact", 1.0, ""),
    ("max_damage_per_block", "max damage", 1.0, "per block"),
)
#: The prefix of a parameter column (as in the points export).
PARAM_PREFIX = "param."
#: Columns of a KPI table besides the parameters and the KPIs.
RUN_COLUMNS = ("run_id", "index", "state", "reused_from")


def kpi_values(kpis: RunKpis) -> dict[str, Any]:
    """The ``run_kpis`` column values of ``kpis`` (:data:`SWEEP_KPIS`)."""
    values = {k: v for k, v in vars(kpis).items() if k != "contact_loss_band_hz"}
    band = kpis.contact_loss_band_hz
    values["contact_loss_low_hz"], values["contact_loss_high_hz"] = band or (None, None)
    return {k: values[k] for k in SWEEP_KPIS}


def kpis_of_row(row: RunKpi) -> RunKpis:
    """The :class:`RunKpis` of a stored row (the inverse of :func:`kpi_values`)."""
    values = {k: getattr(row, k) for k in SWEEP_KPIS}
    low, high = values.pop("contact_loss_low_hz"), values.pop("contact_loss_high_hz")
    band = (low, high) if low is not None and high is not None else None
    return RunKpis(**values, contact_loss_band_hz=band)


def computed_run_kpis(session: Session, run: Run, study: Study | None = None) -> RunKpis:
    """The figures of merit of ``run`` from its stored points (flushed ones included)."""
    study = study if study is not None else session.get_one(Study, run.study_id)
    rows, _ = repository.run_point_rows(session=session, run=run, limit=2**31 - 1, offset=0,
                                        extra=False)
    return run_kpis(run_curves(rows, continuation=is_continuation(study.spec or {})))


def store_run_kpis(session: Session, run: Run, study: Study | None = None) -> RunKpi:
    """Compute ``run``'s figures of merit from its stored points and insert or replace its
    ``run_kpis`` row (flushes, never commits): called in the transaction that ends a run
    ``succeeded`` and for a run copied from another (reuse). A new row takes the durability
    columns of the newest succeeded analysis covering the run; a replaced row keeps them."""
    values = kpi_values(computed_run_kpis(session, run, study))
    row = session.scalars(select(RunKpi).where(RunKpi.run_id == run.id)).one_or_none()
    if row is None:
        row = RunKpi(run_id=run.id, study_id=run.study_id, **values,
                     **run_durability_kpis(session, run))
        session.add(row)
    else:
        for name, value in values.items():
            setattr(row, name, value)
    session.flush()
    return row


def parameter_rows(run: Run) -> list[RunParameter]:
    """``run_parameters`` rows of ``run``: one per numeric, finite parameter (booleans and
    text are left out: they cannot be compared as numbers)."""
    rows = []
    for path, value in (run.parameters or {}).items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if math.isfinite(float(value)):
            rows.append(RunParameter(run_id=run.id, study_id=run.study_id, path=path,
                                     value=float(value)))
    return rows


def durability_kpis(damage: Iterable[Mapping[str, Any]]) -> dict[str, float | None]:
    """Durability KPIs of an analysis from its damage rows (``mode``, ``safety_factor``,
    ``damage_per_block``): the least safety factor per mode over teeth, members, flanks and
    Miner variants (None: no finite one, the flank is never loaded), the largest damage per
    block."""
    factors: dict[str, list[float]] = {"bending": [], "contact": []}
    damage_per_block: list[float] = []
    for row in damage:
        sf, d = _number(row.get("safety_factor")), _number(row.get("damage_per_block"))
        if sf is not None and row.get("mode") in factors:
            factors[str(row["mode"])].append(sf)
        if d is not None:
            damage_per_block.append(d)
    return {"min_safety_factor_bending": min(factors["bending"], default=None),
            "min_safety_factor_contact": min(factors["contact"], default=None),
            "max_damage_per_block": max(damage_per_block, default=None)}


def analysis_run_ids(analysis: DurabilityAnalysis) -> list[uuid.UUID]:
    """The runs an analysis covers: its run, or every run a study analysis read."""
    if analysis.scope == "run" and analysis.run_id is not None:
        return [analysis.run_id]
    return [uuid.UUID(r) for r in (analysis.provenance or {}).get("run_ids", [])]


def store_durability_kpis(session: Session, analysis: DurabilityAnalysis,
                          damage: Iterable[Mapping[str, Any]]) -> None:
    """Fill the durability columns of every run ``analysis`` covers from its damage rows
    (a run without a ``run_kpis`` row gets one first); flushes, never commits."""
    values = durability_kpis(damage)
    for run_id in analysis_run_ids(analysis):
        row = session.scalars(select(RunKpi).where(RunKpi.run_id == run_id)).one_or_none()
        if row is None:
            run = session.get(Run, run_id)
            if run is None or run.state != "succeeded":
                continue
            row = store_run_kpis(session, run)
        for name, value in values.items():
            setattr(row, name, value)
    session.flush()


def run_durability_kpis(session: Session, run: Run) -> dict[str, float | None]:
    """The durability columns of ``run`` from the newest succeeded analysis covering it (all
    None when there is none)."""
    query = (select(DurabilityAnalysis)
             .where(DurabilityAnalysis.study_id == run.study_id,
                    DurabilityAnalysis.state == "succeeded",
                    (DurabilityAnalysis.run_id == run.id) | (DurabilityAnalysis.scope == "study"))
             .order_by(DurabilityAnalysis.finished_at.desc(), DurabilityAnalysis.created.desc()))
    for analysis in session.scalars(query):
        if run.id in analysis_run_ids(analysis):
            damage = session.execute(select(DurabilityDamage.mode, DurabilityDamage.safety_factor,
                                            DurabilityDamage.damage_per_block)
                                     .where(DurabilityDamage.analysis_id == analysis.id))
            return durability_kpis(dict(r._mapping) for r in damage)
    return dict.fromkeys(DURABILITY_KPIS)


def missing_kpis(session: Session, study: Study) -> bool:
    """Whether some succeeded run of ``study`` has no ``run_kpis`` row, or some run with a
    numeric parameter has no ``run_parameters`` row (runs from before migration 0008)."""
    no_kpis = select(Run.id).where(Run.study_id == study.id, Run.state == "succeeded",
                                   ~exists().where(RunKpi.run_id == Run.id))
    if session.execute(no_kpis.limit(1)).first() is not None:
        return True
    if not study_parameter_paths(study):  # nothing numeric to store
        return False
    return any(parameter_rows(run) for run in _runs_without_parameters(session, study))


def _runs_without_parameters(session: Session, study: Study) -> Sequence[Run]:
    return session.scalars(select(Run).where(
        Run.study_id == study.id, ~exists().where(RunParameter.run_id == Run.id))).all()


def fill_missing_kpis(session: Session, study: Study) -> int:
    """Store the ``run_kpis`` rows of ``study``'s succeeded runs that have none and the
    ``run_parameters`` rows of its runs that have none (flushes, never commits); how many
    runs got rows. Lazily, on the first read of a study from before migration 0008."""
    runs = session.scalars(select(Run).where(
        Run.study_id == study.id, Run.state == "succeeded",
        ~exists().where(RunKpi.run_id == Run.id))).all()
    for run in runs:
        store_run_kpis(session, run, study)
    filled = len(runs)
    for run in _runs_without_parameters(session, study):
        rows = parameter_rows(run)
        session.add_all(rows)
        filled += bool(rows)
    session.flush()
    return filled


# --------------------------------------------------------------------------------------------
# A study's KPI table: filters, sorting
# --------------------------------------------------------------------------------------------

_KPI_FILTER_RE = re.compile(r"^\s*([A-Za-z_][\w.\[\]]*)\s*(>=|<=|!=|==|=|>|<)\s*(\S.*?)\s*$")
_OPS: dict[str, Callable[[Any, Any], ColumnElement[bool]]] = {
    ">": lambda c, v: c > v, ">=": lambda c, v: c >= v, "<": lambda c, v: c < v,
    "<=": lambda c, v: c <= v, "=": lambda c, v: c == v, "!=": lambda c, v: c != v}
_TRUE, _FALSE = ("true", "yes", "1"), ("false", "no", "0")


def kpi_table_columns(parameters: Iterable[str]) -> list[str]:
    """Columns of a study's KPI table: :data:`RUN_COLUMNS`, ``param.<path>`` for each
    parameter (sorted), :data:`KPI_FIELDS`."""
    return [*RUN_COLUMNS, *(PARAM_PREFIX + p for p in sorted(parameters)), *KPI_FIELDS]


def _known(parameters: Iterable[str]) -> str:
    return ", ".join(["index", "state", *KPI_FIELDS, *(PARAM_PREFIX + p for p in parameters)])


@dataclass(frozen=True)
class KpiFilter:
    """``column op value`` on a study's KPI table: a KPI column, ``index``, ``state`` (= and
    != only), ``contact_loss`` (true/false, = and != only) or ``param.<path>`` (SI units)."""

    column: str
    op: str
    value: float | str | bool

    @classmethod
    def parse(cls, text: str, parameters: Iterable[str]) -> KpiFilter:
        """Parse ``column op value`` against a study with ``parameters`` (field paths);
        ``ValueError`` naming the column or the bad part."""
        m = _KPI_FILTER_RE.match(text)
        if m is None:
            raise ValueError(f"{text!r} is not 'column op value' with op one of > >= < <= = !=")
        column, op, raw = m.group(1), m.group(2), m.group(3)
        op = "=" if op == "==" else op
        params = list(parameters)
        kpi_column(column, params)
        if column in ("state", *BOOL_KPIS):
            if op not in ("=", "!="):
                raise ValueError(f"column {column!r} is not a number: only = and != apply, "
                                 f"not {op}")
            if column == "state":
                return cls(column, op, raw)
            if raw.lower() not in (*_TRUE, *_FALSE):
                raise ValueError(f"column {column!r} needs true or false, not {raw!r}")
            return cls(column, op, raw.lower() in _TRUE)
        return cls(column, op, filter_number(column, raw))


def kpi_column(name: str, parameters: Sequence[str]) -> str:
    """``name`` if a study with ``parameters`` can filter and sort on it, else ValueError."""
    if name in ("index", "state", *KPI_FIELDS):
        return name
    if name.startswith(PARAM_PREFIX) and name[len(PARAM_PREFIX):] in parameters:
        return name
    what = "parameter" if name.startswith(PARAM_PREFIX) else "column"
    raise ValueError(f"unknown {what} {name!r}; columns: {_known(parameters)}")


def study_parameter_paths(study: Study) -> list[str]:
    """The parameter paths of ``study``'s space, sorted."""
    return sorted(((study.spec or {}).get("space") or {}).get("parameters") or {})


def _sort_key(query: Select[Run, RunKpi], column: str) -> tuple[Select[Run, RunKpi], Any]:
    if column == "index":
        return query, Run.index
    if column == "state":
        return query, Run.state
    if column.startswith(PARAM_PREFIX):
        p = aliased(RunParameter)
        query = query.outerjoin(p, and_(p.run_id == Run.id,
                                        p.path == column[len(PARAM_PREFIX):]))
        return query, p.value
    return query, getattr(RunKpi, column)


def _condition(f: KpiFilter) -> ColumnElement[bool]:
    if f.column == "index":
        return _OPS[f.op](Run.index, f.value)
    if f.column == "state":
        return _OPS[f.op](Run.state, f.value)
    if f.column.startswith(PARAM_PREFIX):
        return exists().where(RunParameter.run_id == Run.id,
                              RunParameter.path == f.column[len(PARAM_PREFIX):],
                              _OPS[f.op](RunParameter.value, f.value))
    return _OPS[f.op](getattr(RunKpi, f.column), f.value)


def study_kpi_rows(session: Session, study: Study, *, filters: Sequence[KpiFilter] = (),
                   sort: str = "index", order: str = "asc", limit: int = 2**31 - 1,
                   offset: int = 0) -> tuple[list[dict[str, Any]], int]:
    """A page of ``study``'s KPI table (one row per run, :func:`kpi_table_columns`; KPIs
    None for a run without a ``run_kpis`` row, e.g. one still running) matching every
    filter, sorted on ``sort`` (missing values last, then by index), and the count."""
    base = (select(Run, RunKpi).outerjoin(RunKpi, RunKpi.run_id == Run.id)
            .where(Run.study_id == study.id, *(_condition(f) for f in filters)))
    count = session.scalar(select(func.count()).select_from(
        base.with_only_columns(Run.id).subquery())) or 0
    query, key = _sort_key(base, sort)
    key = key.desc() if order == "desc" else key.asc()
    query = query.order_by(key.nulls_last(), Run.index).limit(limit).offset(offset)
    paths = study_parameter_paths(study)
    rows = []
    for run, kpi in session.execute(query).all():
        row: dict[str, Any] = {"run_id": run.id, "index": run.index, "state": run.state,
                               "reused_from": run.reused_from}
        row.update({PARAM_PREFIX + p: run.parameters.get(p) for p in paths})
        row.update({k: getattr(kpi, k) if kpi is not None else None for k in KPI_FIELDS})
        rows.append(row)
    return rows, int(count)


def backfill_study_kpis(settings: Settings, session: Session, study: Study) -> bool:
    """Store the missing ``run_kpis``/``run_parameters`` rows of ``study``
    (:func:`fill_missing_kpis`) in a write transaction of their own, if any are missing;
    ``session``'s read transaction is ended first, so its next query sees them. Whether
    anything was missing. A concurrent reader that stored them first is no error."""
    if not missing_kpis(session, study):
        return False
    session.commit()  # nothing written: ends the read snapshot (objects stay loaded)
    try:
        with write_session(settings) as writer:
            fill_missing_kpis(writer, writer.get_one(Study, study.id))
    except IntegrityError:
        pass  # another request stored the same rows between our check and our write
    return True


def kpi_table(rows: Sequence[Mapping[str, Any]], parameters: Sequence[str],
              meta: Mapping[str, str]) -> pa.Table:
    """The KPI table of :func:`study_kpi_rows` as Arrow (ids as text), with units and
    ``meta`` (provenance) in the schema metadata under ``hypodyn.*`` keys."""
    types: dict[str, pa.DataType] = {"run_id": pa.string(), "index": pa.int64(),
                                     "state": pa.string(), "reused_from": pa.string()}
    types.update({k: pa.bool_() if k in BOOL_KPIS else pa.int64() if k in INT_KPIS
                  else pa.float64() for k in KPI_FIELDS})
    columns: dict[str, pa.Array] = {}
    for name in kpi_table_columns(parameters):
        values = [r.get(name) for r in rows]
        if name in ("run_id", "reused_from"):
            values = [None if v is None else str(v) for v in values]
        if name in types:
            columns[name] = pa.array(values, types[name])
        elif all(v is None or (isinstance(v, int | float) and not isinstance(v, bool))
                 for v in values):
            columns[name] = pa.array([None if v is None else float(v) for v in values],
                                     pa.float64())
        else:  # a parameter of another kind: its JSON text
            columns[name] = pa.array([None if v is None else json.dumps(v) for v in values],
                                     pa.string())
    units = {**dict.fromkeys(RUN_COLUMNS, ""), **{PARAM_PREFIX + p: "SI" for p in parameters},
             **KPI_UNITS}
    return with_metadata(pa.table(columns), {**meta, "hypodyn.table": "kpis",
                                              "hypodyn.units": json.dumps(units)})
