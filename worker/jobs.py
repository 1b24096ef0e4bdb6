"""The domain work of a run, shared by the Celery tasks and the embedded pool.

:func:`execute_chunk` is one chunk of one run, in three short transactions around a compute
phase that holds no database lock:

1. **Claim** (study row locked, then the run row): skip a chunk that is already done, a stale
   message (its generation is below the run's), a run that is terminal, or a cancelled study.
   A chunk whose lease is still held was delivered again after its holder died
   (``reject_on_worker_lost`` or the Redis visibility timeout): that starts a new attempt, or
   ends the run ``failed_resource`` once ``max_attempts`` attempts have started (service.md
   §4.1). The claim writes a fresh lease into the checkpoint.
2. **Compute** the chunk's points, a heartbeat thread keeping ``heartbeat_at`` fresh.
3. **Commit** the chunk's RunPoint rows, tooth histories and the new checkpoint (continuation
   state as a list) with ``chunks_done``/``points_done`` in one transaction, only while the
   lease is still ours; rows that exist already are skipped. The last chunk succeeds the run
   (and settles the study); otherwise the next chunk goes to the outbox, dispatched after the
   commit. A killed worker costs at most the chunk it held and never duplicates a row.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import threading
import uuid
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from service.cli.nltv import scalar_row
from service.cli.reports import modes_payload
from service.db import models
from service.db.arrays import store_array
from service.db.session import write_session
from service.jsonsafe import json_safe
from service.settings import Settings
from service.studies import (
    Chunk,
    StudySpec,
    add_chunk_message,
    apply_parameters,
    checkpoint,
    chunk_plan,
    end_run,
    lock_run,
    lock_study,
    requeue_run,
    settle_study,
    utcnow,
)
from solver.design import Design, parse_design
from solver.linear import frequency_response, modes
from solver.ltca.builtin import generate_ltca
from solver.ltca.format import loads
from solver.mesh_params import MeanMesh, MeshTable, constant_mesh
from solver.model import build_model
from solver.nltv.history import all_tooth_histories
from solver.nltv.outputs import PointSummary, summarize
from solver.nltv.steady import SteadyState, solve_point
from solver.nltv.system import NltvOptions, NltvSystem, build_nltv_system
from solver.synthesis import SynthesisOptions, synthesize

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

#: RunPoint columns filled from the solver's PointSummary of the same name.
SUMMARY_COLUMNS = ("status", "period", "dte_rms", "dte_peak_to_peak", "angular_dte_rms",
                   "angular_dte_peak_to_peak", "mean_force", "dynamic_force_rms",
                   "dynamic_force_peak_to_peak", "dynamic_factor", "regime",
                   "separation_fraction")
#: Units of a tooth-history blob's columns: time, roll from engagement start, force, QS force.
TOOTH_HISTORY_UNITS = "s,rad,N,N"
#: Heartbeats per heartbeat timeout (a stale run has missed this many in a row).
HEARTBEATS_PER_TIMEOUT = 4
#: NLTV systems kept per process (continuation chunks of a run reuse theirs).
SYSTEM_CACHE_SIZE = 16


def worker_id() -> str:
    """``host:pid/thread`` of the calling process and thread."""
    return f"{socket.gethostname()}:{os.getpid()}/{threading.current_thread().name}"


# --------------------------------------------------------------------------------------------
# Mesh and system of a run
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class RunMesh:
    """The mesh of one design variant: mean parameters, the table when synthesized."""

    label: str
    mean: MeanMesh
    table: MeshTable | None
    torque: float


def build_mesh(design: Design, spec: StudySpec, ltca_text: str | None) -> RunMesh:
    """The mesh of ``spec.mesh`` for ``design`` (the run's variant); run torque = mesh.torque
    or the variant's operating.pinion_torque. An LTCA dataset with one load case is used at
    that case's torque; with several, at the run torque."""
    mesh = spec.mesh
    torque = mesh.torque if mesh.torque is not None else design.operating.pinion_torque
    if mesh.kind == "constant":
        return RunMesh("constant single-point (design mesh_constant)", constant_mesh(design),
                       None, torque)
    if mesh.kind == "builtin":
        data = generate_ltca(design, [torque])
        label = f"{mesh.model}-point, built-in LTCA"
    else:
        assert ltca_text is not None
        data = loads(ltca_text, design)
        label = f"{mesh.model}-point from LTCA dataset {mesh.ltca_dataset_id}"
    case = None if len(data.load_cases) == 1 else torque
    table = synthesize(data, design, model=mesh.model, pinion_torque=case)
    return RunMesh(label, table.mean(), table, torque)


def build_system(design: Design, mesh: RunMesh) -> NltvSystem:
    if mesh.table is not None:
        return build_nltv_system(design, mesh.table, pinion_torque=mesh.torque)
    amplitude = np.array([design.operating.transmission_error_amplitude + 0j])
    return build_nltv_system(design, mesh.mean, te_amplitude=amplitude, pinion_torque=mesh.torque)


_systems: OrderedDict[tuple[str, str], tuple[RunMesh, NltvSystem]] = OrderedDict()
_systems_lock = threading.Lock()


def _cached_system(key: tuple[str, str], make: Callable[[], tuple[RunMesh, NltvSystem]]
                   ) -> tuple[RunMesh, NltvSystem]:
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


# --------------------------------------------------------------------------------------------
# Claim
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Claim:
    """Everything the compute phase needs, as plain data (no ORM object crosses it)."""

    run_id: uuid.UUID
    study_id: uuid.UUID
    chunk: int
    n_chunks: int
    part: Chunk
    token: str
    spec: StudySpec
    design_body: dict[str, Any]
    parameters: dict[str, Any]
    y0: list[float] | None
    ltca_text: str | None

    @property
    def cache_key(self) -> tuple[str, str]:
        return str(self.study_id), json.dumps(self.parameters, sort_keys=True)


def _ltca_text(session: Session, dataset_id: uuid.UUID | None) -> str:
    from service import repository

    dataset = session.get(models.LtcaDataset, dataset_id)
    if dataset is None:
        raise LookupError(f"LTCA dataset {dataset_id} no longer exists")
    return repository.ltca_text(session=session, dataset=dataset)


def _claim(session: Session, settings: Settings, run_id: uuid.UUID, chunk: int,
           attempt: int | None) -> tuple[str, Claim | None]:
    run = session.get(models.Run, run_id)
    if run is None:
        return "skipped: no such run", None
    study = lock_study(session, run.study_id)
    run = lock_run(session, run_id)
    if study is None or run is None:
        return "skipped: no such run", None
    cp = checkpoint(run)
    generation = int(cp.get("generation", 1))
    if run.state in models.TERMINAL_RUN_STATES:
        return f"skipped: run is {run.state}", None
    if chunk < run.chunks_done:
        return f"skipped: chunk {chunk} is done", None
    if chunk > run.chunks_done:
        return f"skipped: chunk {chunk} is ahead of the checkpoint ({run.chunks_done})", None
    if attempt is not None and attempt < generation:
        return f"skipped: stale message (attempt {attempt} < {generation})", None
    if study.cancel_requested:
        end_run(session, study, run, "cancelled")
        return "cancelled", None
    lease = cp.get("lease")
    if lease is not None:
        reason = f"chunk {chunk} delivered again after its worker {lease.get('worker')} was lost"
        if not requeue_run(session, study, run, reason, settings.max_attempts):
            log.warning("run %s: %s; failed_resource", run_id, reason)
            return "failed_resource", None
        log.warning("run %s: %s; attempt %d", run_id, reason, run.attempts)
        cp = checkpoint(run)
    elif run.attempts == 0:
        run.attempts = 1
    now = utcnow()
    token = uuid.uuid4().hex
    cp["lease"] = {"token": token, "chunk": chunk, "generation": int(cp.get("generation", 1)),
                   "worker": worker_id(), "since": now.isoformat()}
    run.checkpoint = cp
    run.state, run.heartbeat_at, run.worker = "running", now, worker_id()
    run.started_at = run.started_at or now
    settle_study(session, study)
    spec = StudySpec.model_validate(study.spec)
    plan = chunk_plan(spec.analysis, int(cp["chunk_points"]))
    part = plan[chunk]
    design = session.get_one(models.Design, study.design_id)
    # read every time (one blob): the cached system may be evicted before the compute phase
    text = _ltca_text(session, spec.mesh.ltca_dataset_id) if spec.mesh.kind == "ltca" else None
    y0 = cp.get("states", {}).get(part.direction) if part.direction in ("up", "down") else None
    return "claimed", Claim(run_id=run.id, study_id=study.id, chunk=chunk, n_chunks=len(plan),
                            part=part, token=token, spec=spec, design_body=dict(design.body),
                            parameters=dict(run.parameters), y0=y0, ltca_text=text)


# --------------------------------------------------------------------------------------------
# Compute
# --------------------------------------------------------------------------------------------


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


def _variant(claim: Claim) -> Design:
    base = parse_design(claim.design_body).model_dump(mode="json")
    return apply_parameters(base, claim.parameters)


def compute_chunk(settings: Settings, claim: Claim) -> ChunkResult:
    """The chunk's results (no database access)."""
    analysis = claim.spec.analysis
    if analysis.kind != "nltv":
        design = _variant(claim)
        mesh = build_mesh(design, claim.spec, claim.ltca_text)
        model = build_model(design, mesh.mean)
        if analysis.kind == "modes":
            return ChunkResult([], summary=modes_payload(modes(model), mesh.label))
        assert analysis.sweep is not None
        return _lti(model, mesh, analysis.sweep.frequencies())

    def make() -> tuple[RunMesh, NltvSystem]:
        design = _variant(claim)
        mesh = build_mesh(design, claim.spec, claim.ltca_text)
        return mesh, build_system(design, mesh)

    mesh, system = _cached_system(claim.cache_key, make)
    assert analysis.sweep is not None
    freqs = analysis.sweep.frequencies()
    options = NltvOptions(record_cycles=analysis.record_cycles)
    histories = analysis.store_tooth_histories and system.kind == "multi"
    part = claim.part
    if part.direction == "independent":
        with ThreadPoolExecutor(max_workers=settings.nltv_workers) as pool:
            states = list(pool.map(lambda i: solve_point(system, float(freqs[i]), options),
                                   part.points))
        final = None
    else:
        states, y = [], (None if claim.y0 is None else np.asarray(claim.y0, dtype=np.float64))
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


def _lti(model: Any, mesh: RunMesh, freqs: FloatArray) -> ChunkResult:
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


# --------------------------------------------------------------------------------------------
# Heartbeat and commit
# --------------------------------------------------------------------------------------------


class Heartbeat:
    """A thread refreshing ``heartbeat_at`` of a running run (or of another row with ``state``
    and ``heartbeat_at``: ``model``, e.g. a durability analysis) until stopped."""

    def __init__(self, settings: Settings, run_id: uuid.UUID,
                 model: type[models.Run] | type[models.DurabilityAnalysis] = models.Run) -> None:
        self._settings, self._run_id, self._model = settings, run_id, model
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True,
                                        name=f"heartbeat-{run_id}")

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=30)

    def _beat(self) -> None:
        interval = self._settings.heartbeat_timeout_s / HEARTBEATS_PER_TIMEOUT
        while not self._stop.wait(interval):
            try:
                with write_session(self._settings) as session:
                    session.execute(update(self._model).where(
                        self._model.id == self._run_id, self._model.state == "running",
                    ).values(heartbeat_at=utcnow()))
            except Exception:  # a missed beat is not fatal; the reaper is the judge
                log.warning("run %s: heartbeat failed", self._run_id, exc_info=True)


def _holding(session: Session, claim: Claim) -> tuple[models.Study, models.Run] | None:
    """Study and run locked, if ``claim`` still holds the run's lease."""
    study = lock_study(session, claim.study_id)
    run = lock_run(session, claim.run_id)
    if study is None or run is None or run.state != "running":
        return None
    lease = checkpoint(run).get("lease") or {}
    if lease.get("token") != claim.token:
        log.warning("run %s chunk %d: lease lost (now %s), results discarded", claim.run_id,
                    claim.chunk, lease.get("worker"))
        return None
    return study, run


def _store_points(session: Session, run_id: uuid.UUID, rows: list[PointRow]) -> None:
    if not rows:
        return
    existing = set(session.execute(select(models.RunPoint.direction, models.RunPoint.point_index)
                                   .where(models.RunPoint.run_id == run_id)).all())
    for row in rows:
        if (row.direction, row.index) in existing:
            continue
        session.add(models.RunPoint(run_id=run_id, direction=row.direction,
                                    point_index=row.index, mesh_frequency_hz=row.frequency,
                                    extra=json_safe(row.extra), **json_safe(row.columns)))
        for pair, data in row.histories:
            blob = store_array(session, data, units=TOOTH_HISTORY_UNITS)
            session.add(models.ToothHistory(run_id=run_id, direction=row.direction,
                                            point_index=row.index, pair=pair,
                                            mesh_frequency_hz=row.frequency, blob_id=blob.id))
    session.flush()


def _run_summary(session: Session, run: models.Run, chunk: ChunkResult) -> dict[str, Any] | None:
    """The run-level summary: modes and LTI as computed; NLTV aggregated over its points."""
    if run.points_total == 0 or (chunk.points and chunk.points[0].direction == "lti"):
        return chunk.summary
    points = session.execute(select(models.RunPoint.status, models.RunPoint.regime,
                                    models.RunPoint.dte_rms, models.RunPoint.dynamic_factor)
                             .where(models.RunPoint.run_id == run.id)).all()
    n_histories = session.scalar(select(func.count()).select_from(models.ToothHistory).where(
        models.ToothHistory.run_id == run.id))

    def count(values: list[str]) -> dict[str, int]:
        return {v: values.count(v) for v in sorted(set(values))}

    factors = [p.dynamic_factor for p in points if math.isfinite(p.dynamic_factor)]
    summary: dict[str, Any] = json_safe({**(chunk.summary or {}), "points": len(points),
                    "statuses": count([p.status for p in points]),
                    "regimes": count([p.regime for p in points]),
                    "max_dte_rms_m": max((p.dte_rms for p in points), default=None),
                    "max_dynamic_factor": max(factors, default=None),
                    "tooth_histories": int(n_histories or 0)})
    return summary


def _commit_chunk(session: Session, claim: Claim, result: ChunkResult) -> str:
    """Write the chunk if the lease is still ours: ``"done"`` (next chunk queued),
    ``"succeeded"``, ``"cancelled"`` or ``"skipped: lease lost"``."""
    held = _holding(session, claim)
    if held is None:
        return "skipped: lease lost"
    study, run = held
    _store_points(session, run.id, result.points)
    cp = checkpoint(run)
    if result.final_state is not None:
        cp["states"] = {**cp.get("states", {}), claim.part.direction: result.final_state}
    cp["lease"] = None
    run.checkpoint = cp
    run.chunks_done = claim.chunk + 1
    run.points_done = min(run.points_total, run.points_done + len(claim.part.points))
    run.heartbeat_at = utcnow()
    if run.chunks_done >= claim.n_chunks:
        session.flush()
        run.summary = _run_summary(session, run, result)
        end_run(session, study, run, "succeeded")
        return "succeeded"
    if study.cancel_requested:
        end_run(session, study, run, "cancelled")
        return "cancelled"
    add_chunk_message(session, run, run.chunks_done)
    return "done"


def _end_live_run(session: Session, run_id: uuid.UUID, error: str, token: str | None,
                  state: str) -> None:
    run = session.get(models.Run, run_id)
    if run is None:
        return
    study = lock_study(session, run.study_id)
    run = lock_run(session, run.id)
    if study is None or run is None or run.state in models.TERMINAL_RUN_STATES:
        return
    lease = checkpoint(run).get("lease") or {}
    if token is not None and lease.get("token") != token:
        return
    end_run(session, study, run, state, error)


def record_failure(settings: Settings, run_id: str | uuid.UUID, error: str,
                   token: str | None = None, state: str = "failed") -> None:
    """End a live run as ``state`` with ``error`` (only while ``token`` holds its lease, if
    given), settling the study."""
    with write_session(settings) as session:
        _end_live_run(session, uuid.UUID(str(run_id)), error, token, state)


def fail_unexpected(settings: Settings, run_id: str | uuid.UUID, exc: BaseException) -> None:
    """Best effort: an unexpected error of a chunk job ends its run ``failed`` with the error."""
    try:
        record_failure(settings, run_id, f"{type(exc).__name__}: {exc}")
    except Exception:
        log.warning("run %s: could not record %r", run_id, exc, exc_info=True)


def execute_chunk(settings: Settings, run_id: str | uuid.UUID, chunk: int,
                  attempt: int | None = None) -> str:
    """Compute chunk ``chunk`` of run ``run_id`` (idempotent; see the module docstring).

    ``attempt`` is the generation the message was sent for (the task id's last part); None
    skips the staleness check. Returns what happened: ``"done"``, ``"succeeded"``,
    ``"failed"``, ``"cancelled"``, ``"failed_resource"`` or ``"skipped: …"``. Errors of the
    computation (bad input, non-convergence, memory, soft time limit) end the run ``failed``
    (``failed_resource`` for MemoryError) with the message; database errors propagate.
    """
    run_uuid = uuid.UUID(str(run_id))
    with write_session(settings) as session:  # the task's one session, short transactions
        outcome, claim = _claim(session, settings, run_uuid, chunk, attempt)
        session.commit()
        if claim is None:
            return outcome
        try:
            with Heartbeat(settings, run_uuid):
                result = compute_chunk(settings, claim)  # no database access in here
        except MemoryError:
            _end_live_run(session, run_uuid, f"chunk {chunk}: out of memory", claim.token,
                          "failed_resource")
            return "failed_resource"
        except Exception as exc:  # the solver's errors, the soft time limit
            log.info("run %s chunk %d failed: %s", run_uuid, chunk, exc, exc_info=True)
            _end_live_run(session, run_uuid, f"chunk {chunk}: {type(exc).__name__}: {exc}",
                          claim.token, "failed")
            return "failed"
        outcome = _commit_chunk(session, claim, result)
    if outcome == "done":
        from service.dispatch import dispatch_pending

        dispatch_pending(settings)
    return outcome


def synthesize_mesh(settings: Settings, dataset_id: str | uuid.UUID, model: str,
                    torque: float | None) -> str:
    """Synthesize and cache a dataset's mesh parameters (idempotent: the cache row's unique
    key decides). Returns ``"cached"``, ``"exists"`` or ``"skipped: …"``."""
    from service import repository

    options = SynthesisOptions()
    options_hash = repository.synthesis_options_hash(options)
    with write_session(settings) as session:
        dataset = session.get(models.LtcaDataset, uuid.UUID(str(dataset_id)))
        if dataset is None:
            return "skipped: no such dataset"
        design = parse_design(session.get_one(models.Design, dataset.design_id).body)
        text = repository.ltca_text(session=session, dataset=dataset)
        if torque is not None and repository.get_mesh_parameters(
                session=session, dataset_id=dataset.id, model=model, pinion_torque=torque,
                options_hash=options_hash) is not None:
            return "exists"
        table = synthesize(loads(text, design), design, model=model,  # type: ignore[arg-type]
                           pinion_torque=torque, options=options)
        repository.save_mesh_parameters(session=session, dataset_id=dataset.id, model=model,
                                        pinion_torque=table.pinion_torque,
                                        options_hash=options_hash,
                                        body=repository.mesh_parameters_body(table))
    log.info("dataset %s: %s-point mesh at %g N·m cached", dataset_id, model,
             table.pinion_torque)
    return "cached"
