"""Runs' curves and figures of merit from their stored summary tables.

The workers store one summary row per operating point (``run_points``); a sweep's jumps and
hysteresis bands are found again here from those rows with the solver's own rule
(:func:`solver.nltv.jumps_and_bands`), and the scalar figures of merit a study table shows
(maxima and where they occur, contact loss, jumps) are taken from the same curves. SI units.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service import repository
from service.db.models import Study
from solver.nltv import jumps_and_bands

#: The summary columns a curve carries (one list per column, ascending mesh frequency).
CURVE_COLUMNS = ("mesh_frequency_hz", "dte_rms", "dte_peak_to_peak", "dynamic_force_rms",
                 "dynamic_factor", "max_pair_force", "separation_fraction", "status", "regime",
                 "point_index")
#: Sweep directions in display order.
DIRECTION_ORDER = ("independent", "up", "down", "lti")


@dataclass(frozen=True)
class Jump:
    """A jump of a continuation sweep between two neighbouring mesh frequencies (Hz)."""

    direction: str
    from_hz: float
    to_hz: float
    ratio: float


@dataclass(frozen=True)
class RunCurves:
    """A run's summary table per sweep direction, with its jumps and hysteresis bands.

    ``curves[direction][column]`` is a list in ascending mesh frequency (None where a value
    is undefined, e.g. a point that did not converge); ``bands_hz`` are (low, high) Hz.
    """

    curves: dict[str, dict[str, list[Any]]]
    jumps: tuple[Jump, ...] = ()
    bands_hz: tuple[tuple[float, float], ...] = ()

    def as_json(self) -> dict[str, Any]:
        return {"curves": self.curves,
                "jumps": [vars(j) for j in self.jumps],
                "bands_hz": [list(b) for b in self.bands_hz]}


@dataclass(frozen=True)
class RunKpis:
    """Figures of merit of one run (None where the run has no such point).

    Maxima are over every sweep direction; ``*_hz`` is the mesh frequency of the maximum;
    ``contact_loss`` says whether any point lost contact (separation fraction > 0) and
    ``contact_loss_band_hz`` spans those points; ``hysteresis_width_hz`` sums the bands;
    ``points_not_periodic`` counts NLTV points that found no periodic steady state.
    """

    max_dte_rms: float | None = None
    max_dte_rms_hz: float | None = None
    max_dte_peak_to_peak: float | None = None
    max_dte_peak_to_peak_hz: float | None = None
    max_dynamic_force_rms: float | None = None
    max_dynamic_factor: float | None = None
    max_pair_force: float | None = None
    max_separation_fraction: float | None = None
    contact_loss: bool = False
    contact_loss_band_hz: tuple[float, float] | None = None
    jumps: int = 0
    hysteresis_width_hz: float = 0.0
    points: int = 0
    points_not_periodic: int = 0

    def as_json(self) -> dict[str, Any]:
        out = dict(vars(self))
        if self.contact_loss_band_hz is not None:
            out["contact_loss_band_hz"] = list(self.contact_loss_band_hz)
        return out


#: The KPI columns a table of runs shows: (name, label, unit scale, unit).
KPI_COLUMNS: tuple[tuple[str, str, float, str], ...] = (
    ("max_dte_rms", "max DTE RMS", 1e6, "µm"),
    ("max_dte_rms_hz", "max DTE RMS at", 1.0, "Hz"),
    ("max_dte_peak_to_peak", "max DTE p-p", 1e6, "µm"),
    ("max_dynamic_force_rms", "max dyn. force RMS", 1e-3, "kN"),
    ("max_dynamic_factor", "max dyn. factor", 1.0, ""),
    ("max_pair_force", "max tooth-pair force", 1e-3, "kN"),
    ("max_separation_fraction", "max separation", 1.0, ""),
    ("jumps", "jumps", 1.0, ""),
    ("hysteresis_width_hz", "hysteresis", 1.0, "Hz"),
)


def _number(value: Any) -> float | None:
    if value is None:
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def is_continuation(spec: Mapping[str, Any]) -> bool:
    """Whether a study specification's sweep is a continuation (jumps are looked for)."""
    sweep = (spec.get("analysis") or {}).get("sweep") or {}
    return bool(sweep.get("mode") == "continuation")


def study_curves(session: Session, study: Study) -> dict[uuid.UUID, RunCurves]:
    """The curves of every run of ``study`` that has points, by run id (the summary rows are
    read once, as plain rows)."""
    points, _ = repository.study_point_rows(session=session, study=study, limit=2**31 - 1,
                                            offset=0, extra=False)
    by_run: dict[uuid.UUID, list[dict[str, Any]]] = {}
    for p in points:
        by_run.setdefault(p["run_id"], []).append(p)
    continuation = is_continuation(study.spec or {})
    return {run_id: run_curves(rows, continuation=continuation)
            for run_id, rows in by_run.items()}


def run_curves(rows: Iterable[Mapping[str, Any]], *, continuation: bool) -> RunCurves:
    """Curves of one run from its summary rows (any order; each with the
    :data:`CURVE_COLUMNS` and ``direction``); jumps along continuation sweeps and
    hysteresis bands between up and down, by the solver's rule on the DTE RMS."""
    grouped: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        grouped.setdefault(str(row["direction"]), []).append(row)
    order = sorted(grouped, key=lambda d: (DIRECTION_ORDER.index(d)
                                           if d in DIRECTION_ORDER else len(DIRECTION_ORDER), d))
    curves: dict[str, dict[str, list[Any]]] = {}
    for direction in order:
        points = sorted(grouped[direction], key=lambda r: float(r["mesh_frequency_hz"]))
        curves[direction] = {c: [(_number(p[c]) if c not in ("status", "regime") else p[c])
                                 for p in points] for c in CURVE_COLUMNS}
        curves[direction]["point_index"] = [int(p["point_index"]) for p in points]
    jumps: list[Jump] = []
    amplitudes: dict[str, np.ndarray] = {}
    for direction, curve in curves.items():
        amp = np.array([np.nan if v is None else v for v in curve["dte_rms"]], float)
        freqs = np.array(curve["mesh_frequency_hz"], float)
        if direction not in ("up", "down", "independent") or not np.all(np.isfinite(amp)):
            continue
        amplitudes[direction] = amp
        if freqs.size >= 2:  # each sweep's jumps along its own points, even while running
            found, _ = jumps_and_bands(freqs, {direction: amp}, continuation=continuation)
            jumps += [Jump(j.direction, j.from_hz, j.to_hz, j.ratio) for j in found]
    bands: tuple[tuple[float, float], ...] = ()
    if "up" in amplitudes and "down" in amplitudes:
        up_hz = curves["up"]["mesh_frequency_hz"]
        if up_hz == curves["down"]["mesh_frequency_hz"]:  # both complete over the same points
            _, bands = jumps_and_bands(np.array(up_hz, float), amplitudes, continuation=False)
    return RunCurves(curves=curves, jumps=tuple(jumps), bands_hz=bands)


def _argmax(values: Sequence[float | None], freqs: Sequence[float | None]
            ) -> tuple[float | None, float | None]:
    best: tuple[float | None, float | None] = (None, None)
    for v, f in zip(values, freqs, strict=True):
        if v is not None and (best[0] is None or v > best[0]):
            best = (v, f)
    return best


def run_kpis(curves: RunCurves) -> RunKpis:
    """The figures of merit of a run's curves (see :class:`RunKpis`)."""
    def pooled(column: str) -> tuple[list[float | None], list[float | None]]:
        values: list[float | None] = []
        freqs: list[float | None] = []
        for curve in curves.curves.values():
            values += curve[column]
            freqs += curve["mesh_frequency_hz"]
        return values, freqs

    out: dict[str, Any] = {}
    for name, column in (("max_dte_rms", "dte_rms"), ("max_dte_peak_to_peak", "dte_peak_to_peak"),
                         ("max_dynamic_force_rms", "dynamic_force_rms"),
                         ("max_dynamic_factor", "dynamic_factor"),
                         ("max_pair_force", "max_pair_force"),
                         ("max_separation_fraction", "separation_fraction")):
        value, at = _argmax(*pooled(column))
        out[name] = value
        if name in ("max_dte_rms", "max_dte_peak_to_peak"):
            out[name + "_hz"] = at
    separation, freqs = pooled("separation_fraction")
    lost = [f for s, f in zip(separation, freqs, strict=True)
            if s is not None and s > 0 and f is not None]
    statuses = [s for curve in curves.curves.values() for s in curve["status"]]
    return RunKpis(
        **out,
        contact_loss=bool(lost),
        contact_loss_band_hz=(min(lost), max(lost)) if lost else None,
        jumps=len(curves.jumps),
        hysteresis_width_hz=float(sum(hi - lo for lo, hi in curves.bands_hz)),
        points=len(statuses),
        points_not_periodic=sum(s in ("non_periodic", "max_cycles") for s in statuses),
    )
