"""Sensitivity indices of a study's KPI (``GET /studies/{id}/sensitivity``)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field


class SecondOrderIndex(BaseModel):
    """A second-order Sobol' index of two parameters (saltelli with second_order)."""

    parameters: list[str] = Field(description="the two parameter paths, in space order")
    S2: float | None = Field(description="second-order index (None: not finite)")
    S2_conf: float | None = Field(description="confidence half-width of S2")


class SensitivityRead(BaseModel):
    """Indices per parameter: Sobol' S1, S1_conf, ST, ST_conf (saltelli) or Morris mu,
    mu_star, sigma, mu_star_conf (morris; elementary effects in the KPI's SI unit, not
    scaled). None where SALib's value is not finite (e.g. a KPI equal in every run)."""

    study_id: str = Field(description="the study")
    method: Literal["saltelli", "morris"] = Field(description="the study's space kind")
    kpi: str = Field(description="the KPI analysed (a run_kpis column)")
    kpi_unit: str = Field(description="the KPI's SI unit (that of mu, mu_star, sigma); '' "
                                      "for flags, counts and ratios")
    parameters: list[str] = Field(description="parameter paths, in space order")
    indices: dict[str, dict[str, float | None]] = Field(
        description="parameter path → index name → value")
    second_order: list[SecondOrderIndex] | None = Field(
        description="saltelli with second_order: S2 of each pair; else null")
    runs: int = Field(description="runs analysed (= sample rows)")
    conf_level: float = Field(description="confidence level of the *_conf half-widths")
    num_resamples: int = Field(description="bootstrap resamples of the confidence intervals")
    seed: int | None = Field(description="seed of the bootstrap (the space's seed)")
