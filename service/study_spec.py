"""The study specification: what a parameter study computes, over which parameter space.

A :class:`StudySpec` names the mesh source (:class:`MeshSpec`), the analysis of every run
(:class:`AnalysisSpec`, with its :class:`SweepSpec`) and the parameter space
(:class:`SpaceSpec`) over design field paths (``"backlash"``, ``"supports.pinion.stiffness[0]"``,
:mod:`service.design_paths`), expanded into runs by a method of :mod:`service.doe`. Every model
forbids unknown fields and non-finite numbers, so a bad field fails with its path and the
reason (:func:`spec_error_text`). Units are SI, frequencies in Hz.
"""

from __future__ import annotations

import math
import uuid
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from service.design_paths import field_kind
from service.doe import DOE_METHODS, SpaceKind
from solver.fields import Integer, Name, Number
from solver.vocabulary import AnalysisKind, MeshModel, MeshSourceKind, SweepDirection, SweepMode

#: Most runs one study may expand into.
MAX_RUNS = 10_000
#: Most mesh frequencies of one sweep.
MAX_SWEEP_POINTS = 5_000


class StudySpecError(ValueError):
    """A study specification that cannot run: ``loc`` names the field, ``msg`` the reason."""

    def __init__(self, loc: str, msg: str) -> None:
        self.loc, self.msg = loc, msg
        super().__init__(f"{loc}: {msg}")


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class MeshSpec(_Spec):
    """Where each run's mesh parameters come from."""

    kind: MeshSourceKind = Field(
        description="an uploaded LTCA dataset, the built-in LTCA of each design variant, or the "
                    "design's constant single-point mesh (mesh_constant)")
    ltca_dataset_id: uuid.UUID | None = Field(
        default=None, description="the LTCA dataset (kind 'ltca' only)")
    model: MeshModel = Field(
        default="multi", description="one mesh interface, or one per tooth pair (ltca, builtin)")
    torque: Number | None = Field(
        default=None, gt=0.0,
        description="pinion torque of the mesh synthesis and of the run, N·m; default the "
                    "design variant's operating.pinion_torque")

    @model_validator(mode="after")
    def _dataset(self) -> MeshSpec:
        if self.kind == "ltca" and self.ltca_dataset_id is None:
            raise ValueError("ltca_dataset_id is required with kind 'ltca'")
        if self.kind != "ltca" and self.ltca_dataset_id is not None:
            raise ValueError(f"ltca_dataset_id is only used with kind 'ltca', not {self.kind!r}")
        return self


class SweepSpec(_Spec):
    """Mesh frequencies, linearly spaced from start_hz to stop_hz."""

    start_hz: Number = Field(gt=0.0, description="lowest mesh frequency, Hz")
    stop_hz: Number = Field(gt=0.0, description="highest mesh frequency, Hz")
    n: Integer = Field(ge=1, le=MAX_SWEEP_POINTS, description="number of mesh frequencies")
    mode: SweepMode = Field(
        default="independent",
        description="NLTV: every point from the static state, or each from the previous one")
    direction: SweepDirection = Field(
        default="both", description="NLTV continuation: sweep up, down or both ways")

    @model_validator(mode="after")
    def _range(self) -> SweepSpec:
        if self.n > 1 and not self.start_hz < self.stop_hz:
            raise ValueError(f"start_hz ({self.start_hz:g} Hz) must be below stop_hz "
                             f"({self.stop_hz:g} Hz) when n > 1")
        return self

    def frequencies(self) -> npt.NDArray[np.float64]:
        """The mesh frequencies, shape (n,), Hz, ascending."""
        if self.n == 1:
            return np.array([self.start_hz])
        return np.linspace(self.start_hz, self.stop_hz, self.n)


class AnalysisSpec(_Spec):
    """What each run computes."""

    kind: AnalysisKind = Field(
        description="natural frequencies, linear frequency response, or nonlinear time-varying "
                    "steady states over a sweep")
    sweep: SweepSpec | None = Field(default=None, description="required for lti and nltv")
    record_cycles: Integer = Field(default=32, ge=1, le=1024,
                               description="NLTV: steady-state mesh cycles recorded per point")
    store_tooth_histories: bool = Field(
        default=True, description="NLTV, multi-point mesh: store per-tooth force histories")

    @model_validator(mode="after")
    def _sweep(self) -> AnalysisSpec:
        if self.kind in ("lti", "nltv") and self.sweep is None:
            raise ValueError(f"sweep is required for kind {self.kind!r}")
        if self.kind == "modes" and self.sweep is not None:
            raise ValueError("sweep is not used by kind 'modes'")
        return self


class Range(_Spec):
    """Bounds of a sampled parameter (lhs, sobol, saltelli, morris), SI unit of the field."""

    low: Number = Field(description="lower bound, SI unit of the field")
    high: Number = Field(description="upper bound, SI unit of the field")

    @model_validator(mode="after")
    def _ordered(self) -> Range:
        if not self.low < self.high:
            raise ValueError(f"low ({self.low:g}) must be below high ({self.high:g})")
        return self


class SpaceSpec(_Spec):
    """The parameter space: design field path → values (list, grid) or bounds (sampled)."""

    kind: SpaceKind = Field(
        default="list",
        description="; ".join(f"{m.name}: {m.description}" for m in DOE_METHODS.values()))
    parameters: dict[str, list[Number] | Range] = Field(
        default_factory=dict,
        description="design field path (e.g. 'supports.pinion.stiffness[0]') → list of values "
                    "(list, grid) or {low, high} (lhs, sobol, saltelli, morris), in the "
                    "field's SI unit; "
                    "empty: one run of the design as it is")
    n: Integer | None = Field(default=None, ge=1, le=MAX_RUNS,
                          description="number of samples (lhs, sobol); base samples of a "
                                      "saltelli space (a power of two)")
    seed: Integer | None = Field(default=None, ge=0,
                             description="sampler seed (lhs, sobol, saltelli, morris); default "
                                         "drawn at submission and stored with the study")
    second_order: bool | None = Field(
        default=None, description="saltelli: also sample second-order Sobol' indices (default "
                                  "true; n (2d + 2) runs, else n (d + 2))")
    trajectories: Integer | None = Field(
        default=None, ge=1, le=MAX_RUNS,
        description="morris: number of trajectories r generated, d + 1 runs each")
    levels: Integer | None = Field(
        default=None, ge=1, le=1000,
        description="morris: grid levels p of each parameter's bounds, even (default 4)")
    optimal_trajectories: Integer | None = Field(
        default=None, ge=1, le=MAX_RUNS,
        description="morris: keep the k most spread of the trajectories (2 <= k <= "
                    "trajectories; Campolongo's optimisation)")

    @field_validator("parameters", mode="before")
    @classmethod
    def _paths(cls, v: Any) -> Any:
        if not isinstance(v, dict):
            return v
        out: dict[str, Any] = {}
        for path, values in v.items():
            field_kind(str(path))
            if isinstance(values, list):
                if not values:
                    raise ValueError(f"{path!r}: the list of values is empty")
                for i, x in enumerate(values):
                    if (isinstance(x, bool) or not isinstance(x, int | float)
                            or not math.isfinite(x)):
                        raise ValueError(f"{path!r}: value {i} ({x!r}) is not a finite number")
            elif isinstance(values, dict):
                try:
                    values = Range.model_validate(values)
                except ValidationError as err:
                    raise ValueError(f"{path!r}: {spec_error_text(err)}") from None
            elif not isinstance(values, Range):
                raise ValueError(f"{path!r}: give a list of values (list, grid) or "
                                 "{low, high} (lhs, sobol, saltelli, morris)")
            out[path] = values
        return out

    @field_validator("n", "second_order", "trajectories", "levels", "optimal_trajectories")
    @classmethod
    def _method_field(cls, v: Any, info: ValidationInfo) -> Any:
        kind = info.data.get("kind")
        if v is not None and kind in DOE_METHODS and info.field_name is not None:
            DOE_METHODS[kind].check_field(info.field_name, v, info.data)
        return v

    @model_validator(mode="after")
    def _consistent(self) -> SpaceSpec:
        method = DOE_METHODS[self.kind]
        for path, values in self.parameters.items():
            if method.sampled and not isinstance(values, Range):
                raise ValueError(f"parameters.{path}: {self.kind} needs {{low, high}}, "
                                 "not a list of values")
            if not method.sampled and isinstance(values, Range):
                raise ValueError(f"parameters.{path}: {self.kind} needs a list of values, "
                                 "not {low, high}")
        method.validate(self)
        if self.kind == "saltelli" and self.second_order is None:
            self.second_order = True  # stored explicitly, as the seed is
        if self.kind == "morris" and self.levels is None:
            self.levels = 4
        if self.size > MAX_RUNS:
            raise ValueError(f"the space has {self.size} points, more than {MAX_RUNS}")
        return self

    @property
    def size(self) -> int:
        """Number of runs the space expands into."""
        return DOE_METHODS[self.kind].size(self)


class StudySpec(_Spec):
    """A parameter study: mesh source, analysis and parameter space."""

    name: Name = Field(default="", description="free label")
    mesh: MeshSpec = Field(description="mesh source of every run")
    analysis: AnalysisSpec = Field(description="what every run computes")
    space: SpaceSpec = Field(default_factory=SpaceSpec, description="the runs' parameters")
    reuse: bool = Field(
        default=True, description="reuse the results of runs of this project with the same "
                                  "content key (design variant, mesh source, analysis, solver "
                                  "version); false computes every run again")


def spec_error_text(err: ValidationError) -> str:
    """A pydantic error of a StudySpec as ``field.path: reason`` lines."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"{loc}: {msg}" if loc else msg)
    return "\n".join(lines)
