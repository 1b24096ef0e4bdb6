"""A study's KPI table: one row per run with its parameters and stored figures of merit."""

from __future__ import annotations

import uuid

from pydantic import ConfigDict, Field

from service.schemas.common import MaybeFloat, OutputModel


class RunKpiRead(OutputModel):
    """One run of a study with its figures of merit (SI units; null where the run has no such
    point, has not succeeded, or no durability analysis covered it). Each parameter of the
    study's space is a ``param.<field path>`` key beside these."""

    model_config = ConfigDict(extra="allow")

    run_id: uuid.UUID
    index: int = Field(description="the run's index in its study")
    state: str = Field(description="the run's state")
    reused_from: uuid.UUID | None = Field(None, description="the run whose results it reuses")
    max_dte_rms: MaybeFloat = Field(None, description="largest DTE RMS over the sweep, m")
    max_dte_rms_hz: MaybeFloat = Field(None, description="mesh frequency of it, Hz")
    max_dte_peak_to_peak: MaybeFloat = Field(None, description="largest DTE max − min, m")
    max_dte_peak_to_peak_hz: MaybeFloat = Field(None, description="mesh frequency of it, Hz")
    max_dynamic_force_rms: MaybeFloat = Field(None, description="largest dynamic force RMS, N")
    max_dynamic_factor: MaybeFloat = Field(None, description="largest K_v")
    max_pair_force: MaybeFloat = Field(None, description="largest tooth-pair force, N")
    max_separation_fraction: MaybeFloat = Field(None, description="largest fraction of time "
                                                                  "out of contact")
    contact_loss: bool | None = Field(None, description="some point lost contact")
    contact_loss_low_hz: MaybeFloat = Field(None, description="lowest such point, Hz")
    contact_loss_high_hz: MaybeFloat = Field(None, description="highest such point, Hz")
    jumps: int | None = Field(None, description="jumps along the continuation sweeps")
    hysteresis_width_hz: MaybeFloat = Field(None, description="summed hysteresis bands, Hz")
    points: int | None = Field(None, description="operating points")
    points_not_periodic: int | None = Field(None, description="NLTV points without a periodic "
                                                              "steady state")
    min_safety_factor_bending: MaybeFloat = Field(
        None, description="least bending safety factor (newest durability analysis)")
    min_safety_factor_contact: MaybeFloat = Field(
        None, description="least contact (pitting) safety factor")
    max_damage_per_block: MaybeFloat = Field(None, description="largest damage per duty block")
