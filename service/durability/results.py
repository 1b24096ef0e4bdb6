"""Durability results as stored and served: the damage table's columns and units, series for
plots, the K_v map of a summary, and the Parquet/CSV export with its provenance.

One :class:`~service.db.models.DurabilityDamage` row per Miner variant, member, flank, failure
mode and tooth; NULL stands for +inf where a value is not finite (:data:`INFINITE_WHEN_NULL`),
and the export turns it back.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa  # type: ignore[import-untyped]

from service.db import models
from service.durability.report import UNITS
from service.export import hypodyn_version, with_metadata
from solver.durability import DynamicFactorMap

FloatArray = npt.NDArray[np.float64]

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


@dataclass(frozen=True)
class WorstTooth:
    """A Miner variant, member, flank and mode's most damaged tooth (the lowest safety factor
    on a tie): its damage per block and life (h; None: infinite), and over all the group's
    teeth the least safety factor (None: infinite), the largest stress (Pa) and whether each
    passed the static check."""

    miner: str
    member: str
    flank: str
    mode: str
    tooth: int
    damage_per_block: float
    life_h: float | None
    safety_factor: float | None
    max_stress_pa: float
    static_ok: bool
    teeth: int


def worst_teeth(rows: Iterable[models.DurabilityDamage]) -> list[WorstTooth]:
    """One :class:`WorstTooth` per Miner variant, member, flank and mode, in the damage table's
    order (Miner variant, pinion before gear, drive before coast, bending before contact)."""
    groups: dict[tuple[str, str, str, str], list[models.DurabilityDamage]] = {}
    for r in rows:
        groups.setdefault((r.miner, r.member, r.flank, r.mode), []).append(r)
    out = []
    for key in sorted(groups, key=lambda k: (k[0], k[1] != "pinion", k[2] != "drive", k[3])):
        teeth = groups[key]
        top = max(teeth, key=lambda r: (r.damage_per_block,
                                        -(math.inf if r.safety_factor is None
                                          else r.safety_factor), -r.tooth))
        factors = [r.safety_factor for r in teeth if r.safety_factor is not None]
        out.append(WorstTooth(*key, tooth=top.tooth, damage_per_block=top.damage_per_block,
                              life_h=top.life_h, safety_factor=min(factors) if factors else None,
                              max_stress_pa=max(r.max_stress_pa for r in teeth),
                              static_ok=all(r.static_ok for r in teeth), teeth=len(teeth)))
    return out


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
