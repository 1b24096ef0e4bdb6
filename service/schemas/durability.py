"""Durability analyses: the job, the per-tooth damage table, LDD/LRD and the K_v map. The
request itself is :class:`service.durability.request.DurabilityRequest`."""

from __future__ import annotations

import uuid
from typing import Any

from pydantic import Field

from service.lifecycle import AnalysisScope, AnalysisState
from service.schemas.common import MaybeFloat, OutputModel, Resource, UtcDatetime
from solver.vocabulary import FailureMode, Flank, Member

DurabilityState = AnalysisState
DurabilityScope = AnalysisScope


class DurabilityCreated(OutputModel):
    """The queued analysis (202); poll ``GET /durability/{id}``."""

    id: uuid.UUID
    scope: DurabilityScope = Field(description="one run, or every run of a study")
    state: DurabilityState
    study_id: uuid.UUID
    run_id: uuid.UUID | None = Field(description="the analysed run (scope 'run')")


class DurabilityRead(Resource):
    """A durability analysis: state, request, and once succeeded its results and provenance."""

    scope: DurabilityScope
    study_id: uuid.UUID
    run_id: uuid.UUID | None
    state: DurabilityState
    attempts: int = Field(description="executions started (worker-loss redeliveries count)")
    error: str = Field(description="why it failed ('' otherwise)")
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None
    spec: dict[str, Any] = Field(description="the validated request, defaults filled in")
    summary: dict[str, Any] | None = Field(
        description="results that are not per tooth: equivalent_torque (exponent, torque N·m "
                    "per mode), worst (tooth per Miner variant, member, flank, mode), "
                    "dynamic_factor (K_v grid with masks), load_distribution (LDD/LRD), duty "
                    "(resolved points: s, N·m, rpm), block_duration_s, required_life_h")
    provenance: dict[str, Any] | None = Field(
        description="tooth_history_ids, run_ids, study_id, design hash, solver_version, the "
                    "material data (per Miner variant) and stress factors used, the duty")


class DamageRowRead(OutputModel):
    """Damage, life and safety factor of one tooth over one duty block. ``null`` in a life or
    safety factor means infinite (the flank is never loaded)."""

    miner: str = Field(description="Miner variant below the S-N knee")
    member: Member
    flank: Flank
    mode: FailureMode = Field(
        description="tooth-root bending, or flank contact (pitting)")
    tooth: int = Field(description="tooth index of the member")
    passes_per_block: float = Field(description="mesh passes of the tooth per block")
    cycles_per_block: float = Field(description="counted load cycles per block (ripple too)")
    main_cycles_per_block: float = Field(
        description="cycles per block starting from zero force: one per loaded pass")
    max_force_n: float = Field(description="largest flank force of the block, N")
    max_stress_pa: float = Field(description="stress at the largest force, Pa")
    static_strength_pa: MaybeFloat = Field(description="static strength, Pa (null: none)")
    static_ok: bool = Field(description="max_stress_pa below the static strength")
    damage_per_block: float = Field(description="Miner damage D per block, dimensionless")
    life_blocks: MaybeFloat = Field(description="D_crit / D, blocks (null: infinite)")
    life_h: MaybeFloat = Field(description="life, h (null: infinite)")
    safety_factor: MaybeFloat = Field(
        description="factor on stress reaching D_crit at required_life_h (null: infinite)")
    required_life_h: float = Field(description="life of the safety factor, h")
    stress_factor: float = Field(description="c_F, Pa/N (bending) or c_H, Pa/N^0.5 (contact)")
    stress_factor_source: str
    sn_knee_stress_pa: float = Field(description="S-N knee stress σ_D, Pa")
    sn_knee_cycles: float = Field(description="S-N knee cycles N_D")
    sn_slope: float = Field(description="S-N slope k1 above the knee")
    sn_slope_below_knee: MaybeFloat = Field(description="slope k2 below the knee (null: ∞)")
    critical_damage: float = Field(description="D_crit")
    block_duration_s: float = Field(description="duty block duration, s")
    wear_depth_per_block_m: MaybeFloat = Field(
        description="Archard wear depth per block at the mean point, m (null: no wear asked)")


class LoadDistributionRead(OutputModel):
    """Load duration (LDD) and load revolution (LRD) distributions of the duty over pinion
    torque bins: bin j holds T_j ≤ T < T_{j+1}, the last bin closed."""

    analysis_id: uuid.UUID
    torque_edges_n_m: list[float] = Field(description="bin edges, N·m, increasing (n + 1)")
    duration_s: list[float] = Field(description="time per bin per block, s (n)")
    pinion_revolutions: list[float] = Field(
        description="pinion revolutions per bin per block (= cycles per pinion tooth) (n)")
    gear_revolutions: list[float] = Field(
        description="ring-gear revolutions per bin per block (n)")
    duration_outside_s: float = Field(description="time at torques outside every bin, s")


class KvPointRead(OutputModel):
    """K_v,tooth of one simulated operating point."""

    run_id: uuid.UUID
    direction: str
    point_index: int
    label: str = Field(description="run<index>:<direction>/<point>, as duty points name it")
    mesh_frequency_hz: float = Field(description="mesh frequency, Hz")
    pinion_speed_rpm: float = Field(description="pinion speed, rpm")
    pinion_torque: float = Field(description="pinion torque, N·m")
    dynamic_factor: MaybeFloat = Field(
        description="K_v,tooth = peak dynamic / peak quasi-static tooth force (null: undefined)")
    contact_loss: bool = Field(description="mesh contact loss (regime or separation)")
    tooth_contact_loss: bool = Field(description="a tooth separated inside its contact window")
    regime: str = Field(description="contact regime of the point summary")
    tooth_history_ids: list[uuid.UUID] = Field(description="the histories it was computed from")


class KvMapRead(OutputModel):
    """K_v over the pinion torque × speed grid of the simulated points (rows: torques)."""

    analysis_id: uuid.UUID
    pinion_speed_rpm: list[float] = Field(description="speed axis, rpm, ascending (n_s)")
    pinion_torque: list[float] = Field(description="torque axis, N·m, ascending (n_t)")
    dynamic_factor: list[list[float | None]] = Field(
        description="K_v (n_t × n_s); null where nothing was simulated")
    simulated: list[list[bool]] = Field(description="a point was simulated in the cell")
    contact_loss: list[list[bool]] = Field(description="mesh contact loss in the cell")
    tooth_contact_loss: list[list[bool]] = Field(description="tooth separation in the cell")
    points: list[KvPointRead]
