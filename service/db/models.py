"""ORM models: the database of record for designs, LTCA uploads, studies, runs and results.

Every resource belongs to a project (directly or through its parent); queries always filter on
the caller's project. Arrays live in ``array_blobs``: compressed bytes with dtype, shape, units
and a SHA-256 checksum verified on read (``service/db/arrays.py``).

Runs and durability analyses are *leased jobs* (:class:`LeasedJob`): the same columns hold
their state, attempts, dispatch generation and the lease of the worker computing them. Their
states and every transition live in :mod:`service.lifecycle`.
"""

from __future__ import annotations

import uuid
from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    Uuid,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: Constraint names that Alembic can rely on, the same on SQLite and PostgreSQL.
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

def utcnow() -> datetime:
    return datetime.now(UTC)


def aware(t: datetime | None) -> datetime | None:
    """``t`` as an aware UTC datetime (SQLite returns naive ones)."""
    return t.replace(tzinfo=UTC) if t is not None and t.tzinfo is None else t


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, list[Any]: JSON}

    id: Mapped[uuid.UUID] = mapped_column(Uuid, primary_key=True, default=uuid.uuid4)
    created: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class LeasedJob:
    """Columns of a job a worker computes under a lease (runs, durability analyses).

    ``generation`` counts dispatches: a message carries the generation it was sent for, and a
    message of an older generation is stale. ``lease`` is the token of the worker computing the
    job (None while nobody does), ``worker`` its ``host:pid/thread``, ``heartbeat_at`` its last
    sign of life; ``attempts`` counts executions started (worker losses included).
    """

    state: Mapped[str] = mapped_column(String(16), default="queued")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    generation: Mapped[int] = mapped_column(Integer, default=1)
    lease: Mapped[str | None] = mapped_column(String(64), nullable=True)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    worker: Mapped[str] = mapped_column(String(200), default="")
    error: Mapped[str] = mapped_column(Text, default="")


class Project(Base):
    __tablename__ = "projects"
    name: Mapped[str] = mapped_column(String(200), unique=True)


class Token(Base):
    """A bearer token of a project, stored as its SHA-256 hex digest, never in clear.

    ``scope`` is ``read-write`` or ``read-only`` (GET and HEAD only); ``expires_at`` (UTC,
    None: never) and ``revoked`` end it; ``last_used_at`` is refreshed at most once a minute
    (``service.auth``).
    """

    __tablename__ = "tokens"
    project_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    label: Mapped[str] = mapped_column(String(200), default="")
    revoked: Mapped[bool] = mapped_column(Boolean, default=False)
    scope: Mapped[str] = mapped_column(String(16), default="read-write")
    expires_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    last_used_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True),
                                                          nullable=True)
    project: Mapped[Project] = relationship()


class IdempotencyRecord(Base):
    """The answer to a creating POST that carried an ``Idempotency-Key`` (``service.idempotency``).

    One row per project and key: the request's method, path and ``request_hash`` (SHA-256 of
    method, path, query and canonical body) and the answer given (``status_code``, the JSON
    ``response``), replayed to a retry of the same request.
    """

    __tablename__ = "idempotency_records"
    __table_args__ = (UniqueConstraint("project_id", "key"),)
    project_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"))
    key: Mapped[str] = mapped_column(String(200))
    method: Mapped[str] = mapped_column(String(8))
    path: Mapped[str] = mapped_column(String(500))
    request_hash: Mapped[str] = mapped_column(String(64))
    status_code: Mapped[int | None] = mapped_column(Integer, nullable=True)
    response: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


class BrowserSession(Base):
    """A signed-in browser of the web study browser (``service.web.sessions``).

    The cookie holds a random secret; the row keeps only its SHA-256 (``secret_hash``), the
    token it was opened with (the session ends when the token is revoked, expires or is
    deleted), the per-session CSRF token its forms carry, and its expiry (UTC).
    """

    __tablename__ = "browser_sessions"
    token_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("tokens.id", ondelete="CASCADE"),
                                                index=True)
    secret_hash: Mapped[str] = mapped_column(String(64), unique=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    expires_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class ArrayBlob(Base):
    """A compressed numpy array. ``sha256`` is of the raw (uncompressed) bytes."""

    __tablename__ = "array_blobs"
    sha256: Mapped[str] = mapped_column(String(64), index=True)
    dtype: Mapped[str] = mapped_column(String(32))
    shape: Mapped[list[Any]] = mapped_column(JSON)
    units: Mapped[str] = mapped_column(String(64), default="")
    codec: Mapped[str] = mapped_column(String(16), default="zlib")
    nbytes: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class Design(Base):
    __tablename__ = "designs"
    __table_args__ = (UniqueConstraint("project_id", "content_hash"),)
    project_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"),
                                                  index=True)
    name: Mapped[str] = mapped_column(String(200))
    content_hash: Mapped[str] = mapped_column(String(64))
    body: Mapped[dict[str, Any]] = mapped_column(JSON)


class LtcaDataset(Base):
    """An uploaded (or built-in) LTCA file in the neutral format, with provenance."""

    __tablename__ = "ltca_datasets"
    __table_args__ = (UniqueConstraint("project_id", "design_id", "content_hash"),)
    project_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"),
                                                  index=True)
    design_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("designs.id", ondelete="CASCADE"))
    content_hash: Mapped[str] = mapped_column(String(64))
    file_format: Mapped[str] = mapped_column(String(8))           # csv | json
    source_tool: Mapped[str] = mapped_column(String(200), default="")
    source_version: Mapped[str] = mapped_column(String(100), default="")
    notes: Mapped[str] = mapped_column(Text, default="")
    size_bytes: Mapped[int] = mapped_column(Integer)
    summary: Mapped[dict[str, Any]] = mapped_column(JSON)         # torques, n_roll, pairs …
    raw_blob_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("array_blobs.id"))


class MeshParameters(Base):
    """Synthesized mesh parameters of a dataset (per-interface table and per-roll arrays)."""

    __tablename__ = "mesh_parameters"
    __table_args__ = (UniqueConstraint("dataset_id", "model", "pinion_torque", "options_hash"),)
    dataset_id: Mapped[uuid.UUID] = mapped_column(
        ForeignKey("ltca_datasets.id", ondelete="CASCADE"), index=True)
    model: Mapped[str] = mapped_column(String(8))
    pinion_torque: Mapped[float] = mapped_column(Float)
    options_hash: Mapped[str] = mapped_column(String(64))
    body: Mapped[dict[str, Any]] = mapped_column(JSON)


class Study(Base):
    __tablename__ = "studies"
    __table_args__ = (UniqueConstraint("project_id", "idempotency_key"),)
    project_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"),
                                                  index=True)
    design_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("designs.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(200), default="")
    idempotency_key: Mapped[str | None] = mapped_column(String(200), nullable=True)
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)   # mesh source, analysis, space (validated)
    state: Mapped[str] = mapped_column(String(16), default="queued")
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    n_runs: Mapped[int] = mapped_column(Integer)
    finished: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: The study this one was derived from (``POST /studies/{id}/derive``), if any.
    parent_id: Mapped[uuid.UUID | None] = mapped_column(
        ForeignKey("studies.id", ondelete="SET NULL"), nullable=True)
    runs: Mapped[list[Run]] = relationship(back_populates="study", order_by="Run.index")


class Run(LeasedJob, Base):
    """One point of a study's parameter space: a design variant and an analysis.

    ``checkpoint`` holds what a resumed run needs besides its columns: ``chunk_points`` (the
    chunking fixed at submission) and ``states`` (the final state of each continuation
    direction, a list of 28 floats, where its next chunk starts).
    """

    __tablename__ = "runs"
    __table_args__ = (UniqueConstraint("study_id", "index"),
                      Index("ix_runs_state_heartbeat", "state", "heartbeat_at"))
    study_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"),
                                                index=True)
    index: Mapped[int] = mapped_column(Integer)
    parameters: Mapped[dict[str, Any]] = mapped_column(JSON)      # field path → value
    chunks_total: Mapped[int] = mapped_column(Integer, default=1)
    chunks_done: Mapped[int] = mapped_column(Integer, default=0)
    points_total: Mapped[int] = mapped_column(Integer, default=0)
    points_done: Mapped[int] = mapped_column(Integer, default=0)
    checkpoint: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    summary: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)  # modes, LTI …
    #: SHA-256 of what the run's results depend on (design variant, mesh source, analysis,
    #: solver version): equal keys in a project give equal results (run reuse).
    content_key: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    #: The succeeded run whose stored results this run reuses, if any.
    reused_from: Mapped[uuid.UUID | None] = mapped_column(
        ForeignKey("runs.id", ondelete="SET NULL"), nullable=True)
    study: Mapped[Study] = relationship(back_populates="runs")


class RunPoint(Base):
    """One operating point of a run's sweep: the queryable summary table.

    Summary floats are NULL where the solver's value is not finite (e.g. the dynamic factor
    of a point whose mean force is zero): SQLite cannot store NaN, and NULL never matches a
    filter, which is the honest answer for an undefined quantity.
    """

    __tablename__ = "run_points"
    __table_args__ = (UniqueConstraint("run_id", "direction", "point_index"),)
    run_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"),
                                              index=True)
    direction: Mapped[str] = mapped_column(String(16))            # independent | up | down | lti
    point_index: Mapped[int] = mapped_column(Integer)
    mesh_frequency_hz: Mapped[float] = mapped_column(Float)
    status: Mapped[str] = mapped_column(String(16))
    period: Mapped[int] = mapped_column(Integer, default=0)
    dte_rms: Mapped[float | None] = mapped_column(Float, nullable=True)
    dte_peak_to_peak: Mapped[float | None] = mapped_column(Float, nullable=True)
    angular_dte_rms: Mapped[float | None] = mapped_column(Float, nullable=True)
    angular_dte_peak_to_peak: Mapped[float | None] = mapped_column(Float, nullable=True)
    mean_force: Mapped[float | None] = mapped_column(Float, nullable=True)
    dynamic_force_rms: Mapped[float | None] = mapped_column(Float, nullable=True)
    dynamic_force_peak_to_peak: Mapped[float | None] = mapped_column(Float, nullable=True)
    dynamic_factor: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_pair_force: Mapped[float | None] = mapped_column(Float, nullable=True)
    regime: Mapped[str] = mapped_column(String(16))
    separation_fraction: Mapped[float | None] = mapped_column(Float, nullable=True)
    extra: Mapped[dict[str, Any]] = mapped_column(JSON)           # per-interface arrays, harmonics


class RunParameter(Base):
    """One parameter value of a run, as a row (``runs.parameters`` is JSON, which cannot be
    filtered portably): field path and value."""

    __tablename__ = "run_parameters"
    __table_args__ = (UniqueConstraint("run_id", "path"),
                      Index("ix_run_parameters_study_path", "study_id", "path"))
    run_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    study_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    path: Mapped[str] = mapped_column(String(200))
    value: Mapped[float] = mapped_column(Float)


class RunKpi(Base):
    """A run's figures of merit (``service.kpis.RunKpis``), stored once as columns so a study's
    runs can be filtered and sorted on them; SI units, NULL where the run has no such point.
    The durability columns are filled when an analysis of the run (or its study) succeeds."""

    __tablename__ = "run_kpis"
    run_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"),
                                              unique=True)
    study_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"),
                                                index=True)
    max_dte_rms: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_dte_rms_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_dte_peak_to_peak: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_dte_peak_to_peak_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_dynamic_force_rms: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_dynamic_factor: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_pair_force: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_separation_fraction: Mapped[float | None] = mapped_column(Float, nullable=True)
    contact_loss: Mapped[bool] = mapped_column(Boolean, default=False)
    contact_loss_low_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    contact_loss_high_hz: Mapped[float | None] = mapped_column(Float, nullable=True)
    jumps: Mapped[int] = mapped_column(Integer, default=0)
    hysteresis_width_hz: Mapped[float] = mapped_column(Float, default=0.0)
    points: Mapped[int] = mapped_column(Integer, default=0)
    points_not_periodic: Mapped[int] = mapped_column(Integer, default=0)
    min_safety_factor_bending: Mapped[float | None] = mapped_column(Float, nullable=True)
    min_safety_factor_contact: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_damage_per_block: Mapped[float | None] = mapped_column(Float, nullable=True)


class ToothHistory(Base):
    """The force on one physical tooth pair over its engagement at one operating point.

    The blob is shape (n, 4): time (s), pinion roll angle from engagement start (rad),
    force (N), quasi-static force (N).
    """

    __tablename__ = "tooth_histories"
    __table_args__ = (UniqueConstraint("run_id", "direction", "point_index", "pair"),)
    run_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"),
                                              index=True)
    direction: Mapped[str] = mapped_column(String(16))
    point_index: Mapped[int] = mapped_column(Integer)
    pair: Mapped[int] = mapped_column(Integer)
    mesh_frequency_hz: Mapped[float] = mapped_column(Float)
    blob_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("array_blobs.id"))


class OutboxMessage(Base):
    """A task to enqueue once the transaction that wrote it has committed.

    ``task_id`` is the deterministic id its message carries (``service.outbox``);
    ``dispatched_at`` when it was handed to the broker; ``acked_at`` when a worker's claim
    acknowledged it (whatever the claim decided) or the reaper retired it (its job no longer
    waits for it). A row dispatched and never acknowledged whose message the broker no longer
    holds was lost, and the reaper sends its job again (docs/reliability.md §2.4).
    """

    __tablename__ = "outbox"
    __table_args__ = (Index("ix_outbox_dispatched_at_acked_at", "dispatched_at", "acked_at"),)
    task: Mapped[str] = mapped_column(String(100))
    task_id: Mapped[str] = mapped_column(String(200), index=True, default="")
    payload: Mapped[dict[str, Any]] = mapped_column(JSON)
    dispatched_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True),
                                                           nullable=True, index=True)
    acked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class DurabilityAnalysis(LeasedJob, Base):
    """A durability analysis of one finished run (``scope`` "run") or of a whole study
    ("study"): a job on a worker, its request and, once succeeded, its results.

    ``spec`` is the validated request (``service.durability.DurabilityRequest``, defaults
    filled). ``summary`` holds what is not per tooth: equivalent torques with their exponents,
    the K_v map over torque × speed with its contact-loss masks, the LDD/LRD bins, the worst
    tooth per Miner variant, member, flank and mode. ``provenance`` names every input: the
    tooth-history, run and study ids, the solver version, the material data and stress factors
    used and the resolved duty cycle.
    """

    __tablename__ = "durability_analyses"
    __table_args__ = (Index("ix_durability_analyses_state_heartbeat", "state", "heartbeat_at"),)
    project_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"),
                                                  index=True)
    study_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"),
                                                index=True)
    run_id: Mapped[uuid.UUID | None] = mapped_column(
        ForeignKey("runs.id", ondelete="CASCADE"), nullable=True, index=True)
    scope: Mapped[str] = mapped_column(String(8))                 # run | study
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    summary: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    provenance: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


class DurabilityDamage(Base):
    """Damage, life and safety factor of one tooth, member, flank, failure mode and Miner
    variant over one duty block (the columns of ``hypodyn durability``'s table, SI units and
    hours where the name says so).

    NULL stands for infinity where a value is not finite: ``life_blocks``, ``life_h`` and
    ``safety_factor`` of a flank that is never loaded, ``static_strength_pa`` without a static
    limit, ``sn_slope_below_knee`` of Miner-original.
    """

    __tablename__ = "durability_damage"
    __table_args__ = (UniqueConstraint("analysis_id", "miner", "member", "flank", "mode",
                                       "tooth"),)
    analysis_id: Mapped[uuid.UUID] = mapped_column(
        ForeignKey("durability_analyses.id", ondelete="CASCADE"), index=True)
    miner: Mapped[str] = mapped_column(String(16))                # original|elementary|haibach
    member: Mapped[str] = mapped_column(String(8))                # pinion | gear
    flank: Mapped[str] = mapped_column(String(8))                 # drive | coast
    mode: Mapped[str] = mapped_column(String(8))                  # bending | contact (pitting)
    tooth: Mapped[int] = mapped_column(Integer)
    passes_per_block: Mapped[float] = mapped_column(Float)
    cycles_per_block: Mapped[float] = mapped_column(Float)
    main_cycles_per_block: Mapped[float] = mapped_column(Float)
    max_force_n: Mapped[float] = mapped_column(Float)
    max_stress_pa: Mapped[float] = mapped_column(Float)
    static_strength_pa: Mapped[float | None] = mapped_column(Float, nullable=True)
    static_ok: Mapped[bool] = mapped_column(Boolean)
    damage_per_block: Mapped[float] = mapped_column(Float)
    life_blocks: Mapped[float | None] = mapped_column(Float, nullable=True)
    life_h: Mapped[float | None] = mapped_column(Float, nullable=True)
    safety_factor: Mapped[float | None] = mapped_column(Float, nullable=True)
    required_life_h: Mapped[float] = mapped_column(Float)
    stress_factor: Mapped[float] = mapped_column(Float)
    stress_factor_source: Mapped[str] = mapped_column(String(200))
    sn_knee_stress_pa: Mapped[float] = mapped_column(Float)
    sn_knee_cycles: Mapped[float] = mapped_column(Float)
    sn_slope: Mapped[float] = mapped_column(Float)
    sn_slope_below_knee: Mapped[float | None] = mapped_column(Float, nullable=True)
    critical_damage: Mapped[float] = mapped_column(Float)
    block_duration_s: Mapped[float] = mapped_column(Float)
    wear_depth_per_block_m: Mapped[float | None] = mapped_column(Float, nullable=True)


class DurabilityKv(Base):
    """K_v,tooth of one simulated operating point of an analysis, with its contact loss and
    the tooth histories it was computed from."""

    __tablename__ = "durability_kv"
    __table_args__ = (UniqueConstraint("analysis_id", "run_id", "direction", "point_index"),)
    analysis_id: Mapped[uuid.UUID] = mapped_column(
        ForeignKey("durability_analyses.id", ondelete="CASCADE"), index=True)
    run_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    direction: Mapped[str] = mapped_column(String(16))
    point_index: Mapped[int] = mapped_column(Integer)
    label: Mapped[str] = mapped_column(String(200))
    mesh_frequency_hz: Mapped[float] = mapped_column(Float)
    pinion_speed_rpm: Mapped[float] = mapped_column(Float)
    pinion_torque: Mapped[float] = mapped_column(Float)
    dynamic_factor: Mapped[float | None] = mapped_column(Float, nullable=True)
    contact_loss: Mapped[bool] = mapped_column(Boolean)
    tooth_contact_loss: Mapped[bool] = mapped_column(Boolean)
    regime: Mapped[str] = mapped_column(String(16), default="")
    tooth_history_ids: Mapped[list[Any]] = mapped_column(JSON)
