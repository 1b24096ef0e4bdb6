"""Plain-data views of a :class:`~solver.durability.DurabilityStudy`: the damage table's rows
(one per member × flank × mode × tooth, units in the column names) and the JSON summary (worst
teeth, T_eq with its exponents, the K_v grid with its masks, the duty). ``hypodyn durability``
prints and writes them; the durability worker stores them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from solver.durability import DurabilityStudy

#: Units of the output columns (also in the Parquet metadata).
UNITS = {
    "passes_per_block": "1",
    "cycles_per_block": "1",
    "max_force_n": "N",
    "max_stress_pa": "Pa",
    "static_strength_pa": "Pa",
    "damage_per_block": "1",
    "life_blocks": "1",
    "life_h": "h",
    "safety_factor": "1 (on stress)",
    "required_life_h": "h",
    "stress_factor": "Pa/N (bending) or Pa/N^0.5 (contact)",
    "sn_knee_stress_pa": "Pa",
    "block_duration_s": "s",
    "wear_depth_per_block_m": "m",
}


def _finite(x: float) -> float | None:
    """``x``, or ``None`` where it is not finite (JSON has no infinity)."""
    return float(x) if math.isfinite(x) else None


def damage_rows(study: DurabilityStudy, provenance: dict[str, str]) -> list[dict[str, Any]]:
    """One row per member × flank × mode × tooth, units in the names, provenance columns."""
    wear = {(w.member, w.flank): w for w in study.wear}
    rows = []
    block = study.duty.duration
    for r in study.damage:
        curve = r.curve
        for j in range(r.damage.shape[0]):
            row: dict[str, Any] = {
                "member": r.member,
                "flank": r.flank,
                "mode": r.mode,
                "tooth": j,
                "passes_per_block": float(r.passes[j]),
                "cycles_per_block": float(r.cycles[j]),
                "max_force_n": float(r.max_force[j]),
                "max_stress_pa": float(r.max_stress[j]),
                "static_strength_pa": r.static_strength,
                "static_ok": bool(r.static_ok[j]),
                "damage_per_block": float(r.damage[j]),
                "life_blocks": float(r.life_blocks[j]),
                "life_h": float(r.life[j]) / 3600.0,
                "safety_factor": float(r.safety_factor[j]),
                "required_life_h": r.required_life / 3600.0,
                "stress_factor": r.factors.factor(r.mode),
                "stress_factor_source": r.factors.source,
                "sn_knee_stress_pa": curve.knee_stress,
                "sn_knee_cycles": curve.knee_cycles,
                "sn_slope": curve.slope,
                "sn_slope_below_knee": curve.slope_low,
                "critical_damage": r.critical_damage,
                "block_duration_s": block,
            }
            if (r.member, r.flank) in wear:
                row["wear_depth_per_block_m"] = float(wear[(r.member, r.flank)].depth[j])
            rows.append({**row, **provenance})
    return rows


def study_report(
    study: DurabilityStudy, out: Path | None, provenance: dict[str, str], notes: Sequence[str]
) -> dict[str, Any]:
    """The JSON summary of a study (``--json``; the service stores the same): the worst tooth
    per member, flank and mode, T_eq with its exponents, the K_v grid with its masks, the duty
    (s, N·m, rpm); non-finite values as ``None``."""
    worst = []
    for r in study.damage:
        j = r.worst_tooth
        worst.append(
            {
                "member": r.member,
                "flank": r.flank,
                "mode": r.mode,
                "tooth": j,
                "damage_per_block": float(r.damage[j]),
                "life_h": _finite(float(r.life[j]) / 3600.0),
                "safety_factor": _finite(float(np.min(r.safety_factor))),
                "max_stress_pa": float(np.max(r.max_stress)),
                "static_ok": bool(np.all(r.static_ok > 0.0)),
            }
        )
    kv = study.dynamic_factor
    return {
        **provenance,
        "block_duration_s": study.duty.duration,
        "required_life_h": study.required_life / 3600.0,
        "duty": [
            {
                "label": p.label,
                "pinion_torque": p.pinion_torque,
                "pinion_speed_rpm": p.pinion_speed_rpm,
                "duration_s": p.duration,
            }
            for p in study.duty.points
        ],
        "worst": worst,
        "equivalent_torque": {
            m: {"exponent": p, "torque": t} for m, (p, t) in study.equivalent_torque.items()
        },
        "dynamic_factor": {
            "pinion_speed_rpm": kv.pinion_speed_rpm.tolist(),
            "pinion_torque": kv.pinion_torque.tolist(),
            "kv": [[_finite(x) for x in row] for row in kv.dynamic_factor.tolist()],
            "simulated": kv.simulated.tolist(),
            "contact_loss": kv.contact_loss.tolist(),
            "tooth_contact_loss": kv.tooth_contact_loss.tolist(),
        },
        "notes": list(notes),
        "out": str(out) if out is not None else None,
    }
