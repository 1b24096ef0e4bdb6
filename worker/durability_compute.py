"""The durability computation of a worker: stored per-tooth force histories in, damage rows,
K_v rows, summary and provenance out. No database access: :mod:`worker.durability` reads the
inputs and stores the outcome around it.

Damage is computed for each Miner variant of the request (default elementary and Haibach):
the variant replaces the ``miner`` of both S-N curves of the material. Results: one damage
row per variant, member, flank, mode and tooth (the columns of ``hypodyn durability``'s
table, plus ``main_cycles_per_block``, the cycles that start from zero force: one per loaded
pass); one K_v row per simulated point; the summary (K_v map, T_eq, LDD/LRD, worst teeth)
and the provenance (tooth-history ids, runs, study, solver version, material data and stress
factors used, the resolved duty).
"""

from __future__ import annotations

import importlib.metadata
import uuid
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from service.durability.report import damage_rows, study_report
from service.durability.request import (
    DurabilityRequest,
    base_material,
    stress_factors,
    variant_material,
)
from service.durability.results import DAMAGE_COLUMNS
from service.durability.targets import PointRef, resolve_duty
from service.export import hypodyn_version
from service.jsonsafe import json_safe
from solver.design import Design
from solver.durability import (
    DurabilityStudy,
    DutyCycle,
    SimulatedPoint,
    StressFactors,
    default_duty,
    durability_study,
    duty_from_mapping,
    duty_load_distribution,
    tooth_spectra,
)
from solver.vocabulary import FLANKS, MEMBERS, Flank, Member, ResidueMode

FloatArray = npt.NDArray[np.float64]

#: LDD/LRD bins between min(0, T) and max(0, T) of the duty when no edges are given.
DEFAULT_TORQUE_BINS = 10


#: Longest stress-factor source text stored per row (the whole text is in the provenance).
SOURCE_LENGTH = 200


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


def main_cycles(duty: DutyCycle, design: Design, residue: ResidueMode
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
