"""Results: the per-point summary table of a run's sweep, its filters, per-tooth histories."""

from __future__ import annotations

import math
import re
import uuid
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import Field

from service.schemas.common import MaybeFloat, OutputModel

#: Numeric columns of the summary table: name → (unit, description). Filterable with
#: > >= < <= = !=; the same units go into the Parquet schema metadata of exports.
POINT_NUMERIC_COLUMNS: dict[str, tuple[str, str]] = {
    "point_index": ("", "index of the operating point in its sweep direction"),
    "mesh_frequency_hz": ("Hz", "mesh frequency"),
    "period": ("mesh cycles", "period of the steady response (0: not periodic)"),
    "dte_rms": ("m", "translational dynamic TE, RMS of the fluctuation"),
    "dte_peak_to_peak": ("m", "translational dynamic TE, max − min"),
    "angular_dte_rms": ("rad", "gear-referred angular dynamic TE, RMS"),
    "angular_dte_peak_to_peak": ("rad", "gear-referred angular dynamic TE, max − min"),
    "mean_force": ("N", "mean net mesh force along the mean line of action"),
    "dynamic_force_rms": ("N", "dynamic mesh force, RMS"),
    "dynamic_force_peak_to_peak": ("N", "dynamic mesh force, max − min"),
    "dynamic_factor": ("1", "K_v = max force / mean force"),
    "max_pair_force": ("N", "largest force on one tooth pair"),
    "separation_fraction": ("1", "fraction of the time the whole mesh is out of contact"),
}
#: Text columns of the summary table; filterable with = and != only.
POINT_TEXT_COLUMNS: dict[str, str] = {
    "direction": "sweep direction: independent | up | down | lti",
    "status": "solver status of the point (periodic, non_periodic, max_cycles, ...)",
    "regime": "contact regime: no_impact | single_sided | double_sided",
}

FilterOp = Literal[">", ">=", "<", "<=", "=", "!="]
_FILTER_RE = re.compile(r"^\s*([A-Za-z_]\w*)\s*(>=|<=|!=|==|=|>|<)\s*(\S.*?)\s*$")


def filter_number(column: str, raw: str) -> float:
    """The finite number a ``column op value`` filter compares with (ValueError naming the
    column otherwise)."""
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"column {column!r} needs a number, not {raw!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"column {column!r} needs a finite number, not {raw!r}")
    return value


@dataclass(frozen=True)
class PointFilter:
    """``column op value`` on the summary table, e.g. ``dte_peak_to_peak>2e-6`` (SI units)."""

    column: str
    op: FilterOp
    value: float | str

    @classmethod
    def parse(cls, text: str) -> PointFilter:
        """Parse ``column op value``; ``ValueError`` naming the column or the bad part."""
        m = _FILTER_RE.match(text)
        if m is None:
            raise ValueError(f"{text!r} is not 'column op value' with op one of > >= < <= = !=")
        column, op, raw = m.group(1), m.group(2), m.group(3)
        op = "=" if op == "==" else op
        if column in POINT_TEXT_COLUMNS:
            if op not in ("=", "!="):
                raise ValueError(f"column {column!r} is text: only = and != apply, not {op}")
            return cls(column, op, raw)  # type: ignore[arg-type]
        if column not in POINT_NUMERIC_COLUMNS:
            known = ", ".join([*POINT_NUMERIC_COLUMNS, *POINT_TEXT_COLUMNS])
            raise ValueError(f"unknown column {column!r}; filterable columns: {known}")
        return cls(column, op, filter_number(column, raw))  # type: ignore[arg-type]


class RunPointRead(OutputModel):
    """One operating point of a run's sweep (the run's summary table row); SI units."""

    run_id: uuid.UUID
    direction: str = Field(description=POINT_TEXT_COLUMNS["direction"])
    point_index: int = Field(description=POINT_NUMERIC_COLUMNS["point_index"][1])
    mesh_frequency_hz: float = Field(description="mesh frequency, Hz")
    status: str = Field(description=POINT_TEXT_COLUMNS["status"])
    period: int = Field(description="period of the steady response in mesh cycles (0: none)")
    dte_rms: MaybeFloat = Field(description="translational DTE RMS, m")
    dte_peak_to_peak: MaybeFloat = Field(description="translational DTE max − min, m")
    angular_dte_rms: MaybeFloat = Field(description="angular DTE RMS, rad (gear-referred)")
    angular_dte_peak_to_peak: MaybeFloat = Field(description="angular DTE max − min, rad")
    mean_force: MaybeFloat = Field(description="mean net mesh force, N")
    dynamic_force_rms: MaybeFloat = Field(description="dynamic mesh force RMS, N")
    dynamic_force_peak_to_peak: MaybeFloat = Field(description="dynamic mesh force max − min, N")
    dynamic_factor: MaybeFloat = Field(description="K_v, dimensionless (null if undefined)")
    max_pair_force: MaybeFloat = Field(description="largest tooth-pair force, N")
    regime: str = Field(description=POINT_TEXT_COLUMNS["regime"])
    separation_fraction: MaybeFloat = Field(description="fraction of time out of contact")
    extra: dict[str, Any] = Field(
        default_factory=dict, description="per-interface arrays and harmonics (SI units); in "
                                          "the summary tables only with include=extra")


class StudyPointRead(RunPointRead):
    """A summary-table row of a study: the point with its run's index and parameters."""

    run_index: int = Field(description="index of the run in its study")
    parameters: dict[str, Any] = Field(description="the run's parameters: field path → value")


class ToothHistoryEntry(OutputModel):
    """One stored per-tooth force history of a run."""

    direction: str = Field(description=POINT_TEXT_COLUMNS["direction"])
    point_index: int = Field(description="operating point in that direction")
    pair: int = Field(description="physical tooth-pair label")
    mesh_frequency_hz: float = Field(description="mesh frequency of the point, Hz")
    n_samples: int = Field(description="samples in the history")


class ToothHistoryRead(ToothHistoryEntry):
    """The force on one tooth pair over its engagement at one operating point of one run."""

    run_id: uuid.UUID
    units: dict[str, str] = Field(description="unit of each array")
    time: list[float] = Field(description="time from the start of the recording, s")
    roll_angle: list[float] = Field(
        description="pinion roll angle from the pair's engagement start, rad")
    force: list[float] = Field(description="dynamic tooth-pair force, N")
    quasi_static_force: list[float] = Field(description="quasi-static (LTCA) force, N")


#: Columns of a tooth-history blob, shape (n, 4), and their units (service/db/models.py).
TOOTH_HISTORY_COLUMNS: dict[str, str] = {
    "time": "s", "roll_angle": "rad", "force": "N", "quasi_static_force": "N"}
