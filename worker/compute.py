"""The computation of one chunk of a run: no database access, plain data in and out.

:func:`compute_chunk` takes a :class:`ChunkInput` (what the claim read: the study spec, the
design, the run's parameters, the chunk's points, the continuation state, the LTCA text) and
returns a :class:`ChunkResult`: one :class:`PointRow` per operating point (the ``run_points``
columns, the per-interface extras, the per-tooth force histories) and, for continuation, the
final state. The run's mesh comes from :func:`solver.mesh_source.resolve_mesh`; the NLTV
systems of the last :data:`SYSTEM_CACHE_SIZE` runs are kept per process, so the chunks of a
continuation sweep build theirs once.
"""

from __future__ import annotations

import json
import threading
import uuid
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from service.jsonsafe import json_safe
from service.reports import modes_payload, scalar_row
from service.studies import Chunk, variant_of
from service.study_spec import StudySpec
from solver.design import Design, parse_design
from solver.linear import frequency_response, modes
from solver.ltca.format import loads
from solver.mesh_source import ResolvedMesh, nltv_system, resolve_mesh
from solver.model import HypoidModel, build_model
from solver.nltv.history import all_tooth_histories
from solver.nltv.outputs import PointSummary, summarize
from solver.nltv.steady import SteadyState, solve_point
from solver.nltv.system import NltvOptions, NltvSystem

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ChunkInput:
    """Everything the compute phase needs of a claimed chunk, as plain data.

    ``design_body`` is the study's stored design (parsed once per run and process: the NLTV
    system cache keeps the variant's system); ``y0`` the state (28 floats) a continuation
    chunk starts from; ``ltca_text`` the uploaded LTCA file of a mesh of kind ``ltca``.
    """

    run_id: uuid.UUID
    study_id: uuid.UUID
    spec: StudySpec
    design_body: dict[str, Any]
    parameters: dict[str, Any]
    part: Chunk
    y0: list[float] | None
    ltca_text: str | None

    @property
    def cache_key(self) -> tuple[str, str]:
        """The run's key in the NLTV system cache: study and parameters."""
        return str(self.study_id), json.dumps(self.parameters, sort_keys=True)


def run_design(job: ChunkInput) -> Design:
    """The run's design variant."""
    return variant_of(parse_design(job.design_body), job.parameters)


def run_mesh(design: Design, job: ChunkInput) -> ResolvedMesh:
    """The run's mesh: the study's mesh source for the run's design, at the run torque."""
    mesh = job.spec.mesh
    ltca = loads(job.ltca_text, design) if job.ltca_text is not None else None
    return resolve_mesh(design, mesh.kind, ltca=ltca, model=mesh.model, torque=mesh.torque,
                        ltca_name=f"LTCA dataset {mesh.ltca_dataset_id}")


#: RunPoint columns filled from the solver's PointSummary of the same name.
SUMMARY_COLUMNS = ("status", "period", "dte_rms", "dte_peak_to_peak", "angular_dte_rms",
                   "angular_dte_peak_to_peak", "mean_force", "dynamic_force_rms",
                   "dynamic_force_peak_to_peak", "dynamic_factor", "regime",
                   "separation_fraction")


#: Units of a tooth-history blob's columns: time, roll from engagement start, force, QS force.
TOOTH_HISTORY_UNITS = "s,rad,N,N"


#: NLTV systems kept per process (continuation chunks of a run reuse theirs).
SYSTEM_CACHE_SIZE = 16


_systems: OrderedDict[tuple[str, str], tuple[ResolvedMesh, NltvSystem]] = OrderedDict()


_systems_lock = threading.Lock()


def _cached_system(key: tuple[str, str], make: Callable[[], tuple[ResolvedMesh, NltvSystem]]
                   ) -> tuple[ResolvedMesh, NltvSystem]:
    with _systems_lock:
        if key in _systems:
            _systems.move_to_end(key)
            return _systems[key]
    value = make()
    with _systems_lock:
        _systems[key] = value
        while len(_systems) > SYSTEM_CACHE_SIZE:
            _systems.popitem(last=False)
    return value


@dataclass(eq=False)
class PointRow:
    """One RunPoint row and its tooth histories ((pair, array shape (n, 4)), …)."""

    direction: str
    index: int
    frequency: float
    columns: dict[str, Any]
    extra: dict[str, Any]
    histories: list[tuple[int, FloatArray]] = field(default_factory=list)


@dataclass(eq=False)
class ChunkResult:
    points: list[PointRow]
    final_state: list[float] | None = None
    summary: dict[str, Any] | None = None


def _nltv_row(system: NltvSystem, direction: str, index: int, steady: SteadyState,
              histories: bool) -> PointRow:
    summary: PointSummary = summarize(system, steady)
    scalars = scalar_row(summary)
    columns = {name: scalars[name] for name in SUMMARY_COLUMNS}
    columns["max_pair_force"] = float(np.max(summary.interface_force_max))
    extra = {k: v for k, v in scalars.items() if k not in columns}
    extra["pairs"] = [int(p) for p in system.tables(8).pairs]
    for name in ("interface_force_max", "interface_increment_rms", "interface_dynamic_factor",
                 "interface_engaged_fraction", "interface_separation_fraction",
                 "force_harmonics"):
        extra[name] = getattr(summary, name)
    extra["interface_regime"] = list(summary.interface_regime)
    row = PointRow(direction, index, float(steady.mesh_frequency_hz), columns, {})
    if histories:
        try:
            for h in all_tooth_histories(system, steady):
                data = np.column_stack([h.time, h.roll_angle, h.force, h.quasi_static_force])
                row.histories.append((h.pair, data))
        except ValueError as exc:  # recording too short for a whole engagement
            extra["tooth_history_error"] = str(exc)
    row.extra = json_safe(extra)
    return row


def _lti(model: HypoidModel, mesh: ResolvedMesh, freqs: FloatArray) -> ChunkResult:
    """RunPoint rows of the harmonic response (amplitudes: rms = |x|/√2, peak-to-peak = 2|x|)."""
    fr = frequency_response(model, freqs)
    w = np.asarray(model.mesh_stiffness) / float(np.sum(model.mesh_stiffness))
    dte = np.abs(fr.dte @ w)
    mean_j = np.asarray(mesh.mean.force, dtype=np.float64)
    mean = float(np.sum(mean_j))
    force = np.abs(fr.net_force_loa)
    pair_force = np.abs(fr.mesh_force)
    rows = []
    for i, f in enumerate(fr.mesh_frequencies_hz):
        loss = bool(np.any(pair_force[i] >= mean_j))
        columns = {
            "status": "linear", "period": 1,
            "dte_rms": float(dte[i] / np.sqrt(2)), "dte_peak_to_peak": float(2 * dte[i]),
            "angular_dte_rms": float(abs(fr.angular_dte[i]) / np.sqrt(2)),
            "angular_dte_peak_to_peak": float(2 * abs(fr.angular_dte[i])),
            "mean_force": mean, "dynamic_force_rms": float(force[i] / np.sqrt(2)),
            "dynamic_force_peak_to_peak": float(2 * force[i]),
            "dynamic_factor": float((mean + force[i]) / mean) if mean > 0 else float("nan"),
            "max_pair_force": float(np.max(mean_j + pair_force[i])),
            "regime": "single_sided" if loss else "no_impact", "separation_fraction": 0.0,
        }
        extra = json_safe({"interface_dte_amplitude": np.abs(fr.dte[i]),
                         "interface_force_amplitude": pair_force[i],
                         "pairs": [int(p) for p in mesh.mean.pairs],
                         "regime_basis": "linear prediction: contact loss where |F̂_j| ≥ F̄_j"})
        rows.append(PointRow("lti", i, float(f), columns, extra))
    k = int(np.argmax(np.abs(fr.angular_dte)))
    summary = {"source": mesh.label, "n_frequencies": int(freqs.size),
               "peak_angular_dte_hz": float(fr.mesh_frequencies_hz[k]),
               "peak_angular_dte_rad": float(np.abs(fr.angular_dte[k])),
               "peak_net_force_n": float(np.max(force))}
    return ChunkResult(rows, summary=summary)


def compute_chunk(job: ChunkInput, nltv_workers: int = 1) -> ChunkResult:
    """The chunk's results (no database access); ``nltv_workers`` threads solve the points of
    an independent sweep."""
    analysis = job.spec.analysis
    if analysis.kind != "nltv":
        design = run_design(job)
        mesh = run_mesh(design, job)
        model = build_model(design, mesh.mean)
        if analysis.kind == "modes":
            return ChunkResult([], summary=modes_payload(modes(model), mesh.label))
        assert analysis.sweep is not None
        return _lti(model, mesh, analysis.sweep.frequencies())

    def make() -> tuple[ResolvedMesh, NltvSystem]:
        design = run_design(job)
        mesh = run_mesh(design, job)
        return mesh, nltv_system(design, mesh)

    mesh, system = _cached_system(job.cache_key, make)
    assert analysis.sweep is not None
    freqs = analysis.sweep.frequencies()
    options = NltvOptions(record_cycles=analysis.record_cycles)
    histories = analysis.store_tooth_histories and system.kind == "multi"
    part = job.part
    if part.direction == "independent":
        with ThreadPoolExecutor(max_workers=nltv_workers) as pool:
            states = list(pool.map(lambda i: solve_point(system, float(freqs[i]), options),
                                   part.points))
        final = None
    else:
        states, y = [], (None if job.y0 is None else np.asarray(job.y0, dtype=np.float64))
        for i in part.points:
            s = solve_point(system, float(freqs[i]), options, y0=y)
            y = s.final_state
            states.append(s)
        final = [float(x) for x in y] if y is not None else None
    rows = [_nltv_row(system, part.direction, i, s, histories)
            for i, s in zip(part.points, states, strict=True)]
    summary = {"source": mesh.label, "pinion_torque": mesh.torque,
               "coast_model": system.coast_model}
    return ChunkResult(rows, final_state=final, summary=summary)
