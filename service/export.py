"""Bulk exports of study results as Arrow tables, written as Parquet or CSV.

Two tables per study:

* points: one row per operating point of every run, the run's parameters as ``param.<field
  path>`` columns beside the summary-table columns (SI units);
* tooth histories: long format, one row per sample of every stored per-tooth force history.

Units (column → unit) and provenance (hypodyn version, study id, design id and content hash,
export time) travel in the Parquet schema metadata under ``hypodyn.*`` keys, as JSON text.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from importlib import metadata
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa  # type: ignore[import-untyped]
import pyarrow.csv as pa_csv  # type: ignore[import-untyped]
import pyarrow.parquet as pq  # type: ignore[import-untyped]

from service.db.models import Design, Run, RunPoint, Study, ToothHistory
from service.schemas.results import (
    POINT_NUMERIC_COLUMNS,
    POINT_TEXT_COLUMNS,
    TOOTH_HISTORY_COLUMNS,
)
from solver.vocabulary import ExportFormat

MEDIA_TYPES: dict[str, str] = {"parquet": "application/vnd.apache.parquet",
                               "csv": "text/csv; charset=utf-8"}
#: Summary-table columns in export order.
POINT_COLUMNS = ("direction", "point_index", "mesh_frequency_hz", "status", "period",
                 *(c for c in POINT_NUMERIC_COLUMNS if c not in
                   ("point_index", "mesh_frequency_hz", "period")),
                 "regime")
#: Column types of an export without rows (with rows, Arrow infers them).
_EMPTY_TYPES = {"run_index": pa.int64(), "point_index": pa.int64(), "period": pa.int64(),
                **{c: pa.float64() for c in POINT_NUMERIC_COLUMNS
                   if c not in ("point_index", "period")}}
#: The prefix of run-parameter columns.
PARAM_PREFIX = "param."


def hypodyn_version() -> str:
    """The installed hypodyn version ("0+unknown" when run from an uninstalled tree)."""
    try:
        return metadata.version("hypodyn")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def provenance(study: Study, design: Design) -> dict[str, str]:
    """Provenance of an export of ``study`` (string values, for Parquet metadata)."""
    return {"hypodyn.version": hypodyn_version(), "hypodyn.study_id": str(study.id),
            "hypodyn.study_name": study.name, "hypodyn.design_id": str(design.id),
            "hypodyn.design_hash": design.content_hash,
            "hypodyn.exported_at": datetime.now(UTC).isoformat()}


def point_record(point: RunPoint, run: Run) -> dict[str, Any]:
    """One flat export row: run identity, ``param.*`` columns, summary columns, ``extra``."""
    row: dict[str, Any] = {"run_id": str(run.id), "run_index": run.index,
                           "run_state": run.state}
    row.update({PARAM_PREFIX + k: v for k, v in run.parameters.items()})
    row.update({c: getattr(point, c) for c in POINT_COLUMNS})
    row["extra"] = json.dumps(point.extra, allow_nan=True, separators=(",", ":"))
    return row


def api_point_record(row: Mapping[str, Any]) -> dict[str, Any]:
    """The export row of a point as the API returns it (``GET /studies/{id}/points``)."""
    record: dict[str, Any] = {"run_id": row["run_id"], "run_index": row["run_index"],
                              "run_state": None}
    record.update({PARAM_PREFIX + k: v for k, v in row["parameters"].items()})
    record.update({c: row[c] for c in POINT_COLUMNS})
    record["extra"] = json.dumps(row["extra"], separators=(",", ":"))
    return record


def point_units() -> dict[str, str]:
    """Unit of each summary column ("" for text and counts)."""
    units = {c: unit for c, (unit, _) in POINT_NUMERIC_COLUMNS.items()}
    units.update(dict.fromkeys(POINT_TEXT_COLUMNS, ""))
    units["extra"] = "JSON, SI units"
    return units


def _column(values: list[Any]) -> pa.Array:
    """An Arrow column; mixed-type parameter values fall back to their JSON text."""
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else json.dumps(v) for v in values], pa.string())


def points_table(records: Iterable[Mapping[str, Any]], meta: Mapping[str, str]) -> pa.Table:
    """The points export of ``records`` (from :func:`point_record`), with units and ``meta``."""
    rows = list(records)
    names: list[str] = ["run_id", "run_index", "run_state"]
    params = sorted({k for r in rows for k in r if k.startswith(PARAM_PREFIX)})
    names += [*params, *POINT_COLUMNS, "extra"]
    extra_names = [k for r in rows for k in r if k not in names]
    names += list(dict.fromkeys(extra_names))
    if rows:
        table = pa.table({n: _column([r.get(n) for r in rows]) for n in names})
    else:
        table = pa.table({n: pa.array([], _EMPTY_TYPES.get(n, pa.string())) for n in names})
    units = {**point_units(), **{p: "SI" for p in params}}
    return with_metadata(table, {**meta, "hypodyn.table": "points",
                                  "hypodyn.units": json.dumps(units)})


def tooth_histories_table(
    histories: Iterable[tuple[Run, ToothHistory, npt.NDArray[np.float64]]],
    meta: Mapping[str, str],
) -> pa.Table:
    """Every sample of every history, long format: run, direction, point, pair, sample, the
    four signals of :data:`~service.schemas.results.TOOTH_HISTORY_COLUMNS`."""
    parts: dict[str, list[npt.NDArray[Any]]] = {k: [] for k in (
        "run_index", "direction", "point_index", "pair", "mesh_frequency_hz", "sample",
        *TOOTH_HISTORY_COLUMNS)}
    run_ids: list[npt.NDArray[Any]] = []
    for run, history, samples in histories:
        n = samples.shape[0]
        run_ids.append(np.full(n, str(run.id), dtype=object))
        parts["run_index"].append(np.full(n, run.index, dtype=np.int32))
        parts["direction"].append(np.full(n, history.direction, dtype=object))
        parts["point_index"].append(np.full(n, history.point_index, dtype=np.int32))
        parts["pair"].append(np.full(n, history.pair, dtype=np.int32))
        parts["mesh_frequency_hz"].append(np.full(n, history.mesh_frequency_hz))
        parts["sample"].append(np.arange(n, dtype=np.int32))
        for k, name in enumerate(TOOTH_HISTORY_COLUMNS):
            parts[name].append(samples[:, k])
    types = {"run_index": pa.int32(), "point_index": pa.int32(), "pair": pa.int32(),
             "sample": pa.int32(), "direction": pa.string()}
    columns = {"run_id": pa.array(np.concatenate(run_ids) if run_ids else [], pa.string())}
    for name, chunks in parts.items():
        kind = types.get(name, pa.float64())
        columns[name] = pa.array(np.concatenate(chunks), kind) if chunks else pa.array([], kind)
    units = {"mesh_frequency_hz": "Hz", "sample": "", **TOOTH_HISTORY_COLUMNS}
    return with_metadata(pa.table(columns), {**meta, "hypodyn.table": "tooth_histories",
                                              "hypodyn.units": json.dumps(units)})


def with_metadata(table: pa.Table, meta: Mapping[str, str]) -> pa.Table:
    """``table`` with ``meta`` (text values) added to its schema metadata."""
    return table.replace_schema_metadata({**(table.schema.metadata or {}),
                                          **{k.encode(): v.encode() for k, v in meta.items()}})


def encode(table: pa.Table, fmt: ExportFormat, comments: Iterable[str] = ()) -> bytes:
    """``table`` as Parquet (zstd; metadata kept) or CSV (header row; nulls empty) bytes. CSV
    only: each of ``comments`` becomes a ``# …`` line above the header (units, provenance)."""
    buf = io.BytesIO()
    if fmt == "parquet":
        pq.write_table(table, buf, compression="zstd")
    else:
        for line in comments:
            buf.write(f"# {line}\n".encode())
        pa_csv.write_csv(table, buf)
    return buf.getvalue()


def study_points_file(study: Study, design: Design, points: Iterable[tuple[RunPoint, Run]],
                      fmt: ExportFormat) -> tuple[bytes, str]:
    """The points export of ``study`` (rows of :func:`point_record`, provenance in the
    metadata) encoded as ``fmt``, and its file name."""
    table = points_table((point_record(p, r) for p, r in points), provenance(study, design))
    return encode(table, fmt), f"study-{study.id}-points.{fmt}"


def study_tooth_histories_file(
    study: Study, design: Design,
    histories: Iterable[tuple[Run, ToothHistory, npt.NDArray[np.float64]]],
) -> tuple[bytes, str]:
    """The tooth-histories export of ``study`` as Parquet, and its file name."""
    table = tooth_histories_table(histories, provenance(study, design))
    return encode(table, "parquet"), f"study-{study.id}-tooth-histories.parquet"
