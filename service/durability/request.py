"""The durability request: what to compute from stored per-tooth force histories, validated.

A :class:`DurabilityRequest` is the body of ``POST …/durability`` and the ``spec`` an analysis
stores (defaults filled in): the duty cycle (:class:`DutyPointSpec`), the S-N material data,
stress factors, the required life, the wear coefficient, the Miner variants and the rainflow
residue convention. Stresses in Pa, torques in N·m, speeds in rpm, durations in s, lives in
h. Errors that need the target (a duty point no simulated point matches) are
:class:`DurabilityInputError` (422, located) and :class:`DurabilityConflict` (409).

Requests are de-duplicated by content (:func:`equivalent_analysis`): the same target and the
same request (validated, defaults filled: :func:`canonical`) find the analysis that is queued,
running or has succeeded instead of queueing another; a failed one may be requested again.
"""

from __future__ import annotations

import uuid
from collections.abc import Mapping
from dataclasses import replace
from itertools import pairwise
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator
from sqlalchemy import select
from sqlalchemy.orm import Session

from service.db.models import DurabilityAnalysis
from service.durability.defaults import DEFAULT_BLOCK_S, DEFAULT_REQUIRED_LIFE_H
from service.lifecycle import AnalysisState
from solver.design import Design
from solver.durability import (
    MaterialData,
    StressFactors,
    material_from_mapping,
    stress_factors_from_mapping,
)
from solver.errors import SolverInputError
from solver.fields import Name, Number
from solver.vocabulary import FAILURE_MODES, Flank, Member, MinerVariant, ResidueMode

#: Relative speed mismatch within which a duty point's speed matches a simulated point.
SPEED_TOLERANCE = 0.01


#: Miner variants computed when the request names none.
DEFAULT_MINER_VARIANTS: tuple[MinerVariant, ...] = ("elementary", "haibach")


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


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class DutyPointSpec(_In):
    """One operating point of the duty cycle."""

    pinion_speed_rpm: Number | None = Field(
        default=None, gt=0.0,
        description="pinion speed, rpm: the simulated point of nearest speed within 1 % is "
                    "used (give this or point)")
    point: Name | None = Field(
        default=None, min_length=1,
        description="label of a simulated point, run<index>:<direction>/<point> (give this or "
                    "pinion_speed_rpm)")
    pinion_torque: Number | None = Field(
        default=None,
        description="pinion torque, N·m, signed (coast < 0); default the simulated torque; "
                    "another torque scales the simulated history by |T|/T_sim")
    duration_s: Number | None = Field(default=None, ge=0.0,
                                     description="time at this point per block, s")
    time_share: Number | None = Field(
        default=None, ge=0.0, description="share of block_duration_s (relative weights)")
    label: Name | None = Field(default=None, description="name of the point")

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
    block_duration_s: Number = Field(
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
    required_life_h: Number = Field(default=DEFAULT_REQUIRED_LIFE_H, gt=0.0,
                                   description="life at which the safety factors are taken, h")
    wear_coefficient: Number | None = Field(
        default=None, gt=0.0, description="Archard wear coefficient k_d, m²/N (no wear without)")
    miner_variants: list[MinerVariant] = Field(
        default_factory=lambda: list(DEFAULT_MINER_VARIANTS), min_length=1, max_length=3,
        description="Miner variants below the S-N knee to compute (original, elementary, "
                    "haibach)")
    residue: ResidueMode = Field(
        default="half", description="rainflow residue convention (ASTM half cycles or closed)")
    torque_bin_edges: list[Number] | None = Field(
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
    for mode in FAILURE_MODES:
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


#: States of an analysis a request of the same content is answered with.
REUSABLE_STATES = (AnalysisState.queued, AnalysisState.running, AnalysisState.succeeded)


def canonical(request: DurabilityRequest | None) -> dict[str, Any]:
    """The request as an analysis stores it (``spec``): validated, every default filled in;
    no body and ``{}`` are the default request."""
    return (request or DurabilityRequest()).model_dump(mode="json")


def equivalent_analysis(session: Session, *, study_id: uuid.UUID, run_id: uuid.UUID | None,
                        spec: dict[str, Any]) -> DurabilityAnalysis | None:
    """The newest queued, running or succeeded analysis of the same target (the run, or the
    study for ``run_id`` None) whose stored request equals ``spec`` (:func:`canonical`).

    Race-free only while the caller holds the study's lock
    (:func:`service.lifecycle.lock_study`) until its commit.
    """
    query = select(DurabilityAnalysis).where(
        DurabilityAnalysis.study_id == study_id,
        DurabilityAnalysis.scope == ("run" if run_id is not None else "study"),
        DurabilityAnalysis.state.in_(REUSABLE_STATES))
    if run_id is not None:
        query = query.where(DurabilityAnalysis.run_id == run_id)
    rows = session.scalars(query.order_by(DurabilityAnalysis.created.desc()))
    return next((row for row in rows if row.spec == spec), None)
