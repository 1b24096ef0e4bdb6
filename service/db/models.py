"""ORM models: the database of record for designs, LTCA uploads, studies, runs and results.

Every resource belongs to a project (directly or through its parent); queries always filter on
the caller's project. Arrays live in ``array_blobs``: compressed bytes with dtype, shape, units
and a SHA-256 checksum verified on read (``service/db/arrays.py``).

Run state machine (``Run.state``): queued → running → succeeded | failed | failed_resource |
cancelled; a worker-loss redelivery moves running → running with ``attempts`` + 1, and past
``max_attempts`` to failed_resource.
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

RUN_STATES = ("queued", "running", "succeeded", "failed", "failed_resource", "cancelled")
TERMINAL_RUN_STATES = ("succeeded", "failed", "failed_resource", "cancelled")
STUDY_STATES = ("queued", "running", "completed", "failed", "cancelled")


def utcnow() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, list[Any]: JSON}

    id: Mapped[uuid.UUID] = mapped_column(Uuid, primary_key=True, default=uuid.uuid4)
    created: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Project(Base):
    __tablename__ = "projects"
    name: Mapped[str] = mapped_column(String(200), unique=True)


class Token(Base):
    """A bearer token of a project, stored as its SHA-256 hex digest, never in clear."""

    __tablename__ = "tokens"
    project_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    label: Mapped[str] = mapped_column(String(200), default="")
    revoked: Mapped[bool] = mapped_column(Boolean, default=False)
    project: Mapped[Project] = relationship()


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
    runs: Mapped[list[Run]] = relationship(back_populates="study", order_by="Run.index")


class Run(Base):
    """One point of a study's parameter space: a design variant and an analysis."""

    __tablename__ = "runs"
    __table_args__ = (UniqueConstraint("study_id", "index"),
                      Index("ix_runs_state_heartbeat", "state", "heartbeat_at"))
    study_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"),
                                                index=True)
    index: Mapped[int] = mapped_column(Integer)
    parameters: Mapped[dict[str, Any]] = mapped_column(JSON)      # field path → value
    state: Mapped[str] = mapped_column(String(16), default="queued")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    chunks_total: Mapped[int] = mapped_column(Integer, default=1)
    chunks_done: Mapped[int] = mapped_column(Integer, default=0)
    points_total: Mapped[int] = mapped_column(Integer, default=0)
    points_done: Mapped[int] = mapped_column(Integer, default=0)
    checkpoint: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    worker: Mapped[str] = mapped_column(String(200), default="")
    error: Mapped[str] = mapped_column(Text, default="")
    summary: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)  # modes, LTI …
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
    """A task to enqueue once the transaction that wrote it has committed."""

    __tablename__ = "outbox"
    task: Mapped[str] = mapped_column(String(100))
    payload: Mapped[dict[str, Any]] = mapped_column(JSON)
    dispatched_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True),
                                                           nullable=True, index=True)
