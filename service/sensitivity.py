"""Global sensitivity indices of a study's figures of merit (SALib).

A study sampled by a ``saltelli`` space gets Sobol' indices (first-order ``S1``, total ``ST``
and, when sampled, second-order ``S2``, each with its bootstrap confidence half-width,
``SALib.analyze.sobol.analyze``); a ``morris`` space gets elementary-effect statistics
(``mu``, ``mu_star``, ``sigma``, ``mu_star_conf``, ``SALib.analyze.morris.analyze``, which also
needs the sample matrix, rebuilt from the runs' stored parameters). The analysis is a pure
function on arrays (:func:`analyze`); :func:`study_kpi_values` reads a KPI of every run, in run
index order (run index i = sample row i), from ``run_kpis`` or, for runs without a row, from
their stored points (:func:`service.kpis.computed_run_kpis`). Sobol' indices are
dimensionless; ``mu``, ``mu_star``, ``sigma`` are elementary effects as SALib gives them (not
scaled): the KPI's change, in its SI unit, over a grid step Δ = p / (2 (p - 1)) of the
parameter scaled to [0, 1].
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from sqlalchemy import select
from sqlalchemy.orm import Session

from service import kpis
from service.db.models import Run, RunKpi, Study
from service.doe import MorrisDoe, SaltelliDoe, salib_problem
from service.lifecycle import RunState
from service.study_spec import SpaceSpec

FloatArray = npt.NDArray[np.float64]

#: The space kinds that have sensitivity indices.
SENSITIVITY_KINDS = ("saltelli", "morris")
#: Bootstrap resamples and confidence level of the confidence intervals (SALib's defaults).
NUM_RESAMPLES = 100
CONF_LEVEL = 0.95
#: The KPIs an analysis may take: the columns of ``run_kpis``.
SENSITIVITY_KPIS = kpis.KPI_FIELDS


class NotASensitivityStudy(ValueError):
    """The study's space has no sensitivity indices (HTTP 409)."""


class MissingKpi(ValueError):
    """Some runs have no value of the KPI (not succeeded, or the KPI is undefined; HTTP 409)."""


@dataclass(frozen=True)
class Sensitivity:
    """Indices of one KPI: ``per_parameter[path]`` maps an index name (``S1``, ``S1_conf``,
    ``ST``, ``ST_conf``; or ``mu``, ``mu_star``, ``sigma``, ``mu_star_conf``) to its value
    (None where SALib gives a non-finite one, e.g. a constant KPI); ``second_order`` lists
    ``{"parameters": [a, b], "S2": ..., "S2_conf": ...}`` for a < b in parameter order."""

    method: str
    kpi: str
    parameters: list[str]
    per_parameter: dict[str, dict[str, float | None]]
    second_order: list[dict[str, Any]] | None = None
    runs: int = 0
    conf_level: float = CONF_LEVEL
    num_resamples: int = NUM_RESAMPLES
    seed: int | None = None

    def as_json(self) -> dict[str, Any]:
        return {"method": self.method, "kpi": self.kpi,
                "kpi_unit": kpis.KPI_UNITS.get(self.kpi, ""), "parameters": self.parameters,
                "indices": self.per_parameter, "second_order": self.second_order,
                "runs": self.runs, "conf_level": self.conf_level,
                "num_resamples": self.num_resamples, "seed": self.seed}


def _finite(x: Any) -> float | None:
    v = float(x)
    return v if math.isfinite(v) else None


def sensitivity_space(spec: dict[str, Any]) -> SpaceSpec:
    """The validated space of a stored study spec; :class:`NotASensitivityStudy` unless it is
    a saltelli or morris space."""
    space = SpaceSpec.model_validate(spec.get("space") or {})
    if space.kind not in SENSITIVITY_KINDS:
        raise NotASensitivityStudy(
            "sensitivity indices need a 'saltelli' or 'morris' space; this study's space is "
            f"{space.kind!r}")
    return space


def analyze(space: SpaceSpec, x: FloatArray, y: FloatArray, *, kpi: str = "y") -> Sensitivity:
    """Indices of the outputs ``y`` (shape (runs,), run order = sample order) of a saltelli or
    morris ``space`` sampled as ``x`` (shape (runs, parameters), SI units; Morris only). The
    bootstrap uses :data:`NUM_RESAMPLES`, :data:`CONF_LEVEL` and the space's seed, so the same
    study gives the same confidence intervals."""
    if space.kind not in SENSITIVITY_KINDS:
        raise NotASensitivityStudy(
            "sensitivity indices need a 'saltelli' or 'morris' space; this space is "
            f"{space.kind!r}")
    problem = salib_problem(space)
    names: list[str] = problem["names"]
    size = space.size
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    if y.shape[0] != size:
        raise ValueError(f"the space has {size} samples, got {y.shape[0]} outputs")
    if space.kind == "saltelli":
        from SALib.analyze import sobol

        second = SaltelliDoe.second_order(space)
        res = sobol.analyze(problem, y, calc_second_order=second, num_resamples=NUM_RESAMPLES,
                            conf_level=CONF_LEVEL, seed=space.seed)
        per = {name: {k: _finite(res[k][i]) for k in ("S1", "S1_conf", "ST", "ST_conf")}
               for i, name in enumerate(names)}
        pairs = None
        if second:
            pairs = [{"parameters": [names[i], names[j]], "S2": _finite(res["S2"][i, j]),
                      "S2_conf": _finite(res["S2_conf"][i, j])}
                     for i in range(len(names)) for j in range(i + 1, len(names))]
        return Sensitivity("saltelli", kpi, names, per, pairs, runs=size, seed=space.seed)
    from SALib.analyze import morris

    x = np.asarray(x, dtype=np.float64)
    if x.shape != (size, len(names)):
        raise ValueError(f"the sample matrix must have shape ({size}, {len(names)}), "
                         f"got {x.shape}")
    res = morris.analyze(problem, x, y, num_resamples=NUM_RESAMPLES, conf_level=CONF_LEVEL,
                         num_levels=MorrisDoe.levels(space), seed=space.seed)
    per = {name: {k: _finite(res[k][i]) for k in ("mu", "mu_star", "sigma", "mu_star_conf")}
           for i, name in enumerate(names)}
    return Sensitivity("morris", kpi, names, per, runs=size, seed=space.seed)


def study_kpi_values(session: Session, study: Study, kpi: str
                     ) -> tuple[FloatArray, FloatArray]:
    """``(x, y)``: every run's parameters (shape (runs, parameters), the space's order) and
    its value of ``kpi`` (shape (runs,)), in run index order. From the ``run_kpis`` rows, and
    computed from the stored points for runs that have none. :class:`MissingKpi` names how
    many runs are not succeeded or have no value."""
    if kpi not in SENSITIVITY_KPIS:
        raise ValueError(f"unknown KPI {kpi!r}; one of: {', '.join(SENSITIVITY_KPIS)}")
    paths = list((study.spec.get("space") or {}).get("parameters") or {})
    runs = session.scalars(select(Run).where(Run.study_id == study.id)
                           .order_by(Run.index)).all()
    stored: dict[uuid.UUID, Any] = {run_id: value for run_id, value in session.execute(
        select(RunKpi.run_id, getattr(RunKpi, kpi)).where(RunKpi.study_id == study.id))}
    not_done = sum(r.state != RunState.succeeded for r in runs)
    if not_done:
        raise MissingKpi(f"{not_done} of {len(runs)} runs have not succeeded: sensitivity "
                         f"indices of {kpi} need every run's value")
    values: dict[uuid.UUID, Any] = {r.id: stored.get(r.id) for r in runs}
    for r in runs:
        if r.id not in stored:  # a run from before the run_kpis table: from its points
            computed = {**kpis.kpi_values(kpis.computed_run_kpis(session, r, study)),
                        **kpis.run_durability_kpis(session, r)}
            values[r.id] = computed[kpi]
    lacking = sum(v is None or not math.isfinite(float(v)) for v in values.values())
    if lacking:
        raise MissingKpi(f"{lacking} of {len(runs)} runs have no value of {kpi}: sensitivity "
                         "indices need every run's value")
    x = np.array([[float(r.parameters[p]) for p in paths] for r in runs], dtype=np.float64)
    y = np.array([float(values[r.id]) for r in runs], dtype=np.float64)
    return x.reshape(len(runs), len(paths)), y


def study_sensitivity(session: Session, study: Study, kpi: str) -> Sensitivity:
    """The indices of ``kpi`` over ``study`` (:class:`NotASensitivityStudy`,
    :class:`MissingKpi`, ``ValueError`` for an unknown KPI)."""
    space = sensitivity_space(study.spec)
    x, y = study_kpi_values(session, study, kpi)
    return analyze(space, x, y, kpi=kpi)
