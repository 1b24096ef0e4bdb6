"""Initial schema, generated from service/db/models.py (autogenerate, then reviewed).

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | Sequence[str] | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "array_blobs",
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("dtype", sa.String(length=32), nullable=False),
        sa.Column("shape", sa.JSON(), nullable=False),
        sa.Column("units", sa.String(length=64), nullable=False),
        sa.Column("codec", sa.String(length=16), nullable=False),
        sa.Column("nbytes", sa.Integer(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_array_blobs")),
    )
    op.create_index(op.f("ix_array_blobs_sha256"), "array_blobs", ["sha256"], unique=False)

    op.create_table(
        "outbox",
        sa.Column("task", sa.String(length=100), nullable=False),
        sa.Column("payload", sa.JSON(), nullable=False),
        sa.Column("dispatched_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_outbox")),
    )
    op.create_index(op.f("ix_outbox_dispatched_at"), "outbox", ["dispatched_at"], unique=False)

    op.create_table(
        "projects",
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_projects")),
        sa.UniqueConstraint("name", name=op.f("uq_projects_name")),
    )
    op.create_table(
        "designs",
        sa.Column("project_id", sa.Uuid(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("content_hash", sa.String(length=64), nullable=False),
        sa.Column("body", sa.JSON(), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["project_id"],
            ["projects.id"],
            name=op.f("fk_designs_project_id_projects"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_designs")),
        sa.UniqueConstraint(
            "project_id", "content_hash", name=op.f("uq_designs_project_id_content_hash")
        ),
    )
    op.create_index(op.f("ix_designs_project_id"), "designs", ["project_id"], unique=False)

    op.create_table(
        "tokens",
        sa.Column("project_id", sa.Uuid(), nullable=False),
        sa.Column("token_hash", sa.String(length=64), nullable=False),
        sa.Column("label", sa.String(length=200), nullable=False),
        sa.Column("revoked", sa.Boolean(), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["project_id"],
            ["projects.id"],
            name=op.f("fk_tokens_project_id_projects"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_tokens")),
        sa.UniqueConstraint("token_hash", name=op.f("uq_tokens_token_hash")),
    )
    op.create_table(
        "ltca_datasets",
        sa.Column("project_id", sa.Uuid(), nullable=False),
        sa.Column("design_id", sa.Uuid(), nullable=False),
        sa.Column("content_hash", sa.String(length=64), nullable=False),
        sa.Column("file_format", sa.String(length=8), nullable=False),
        sa.Column("source_tool", sa.String(length=200), nullable=False),
        sa.Column("source_version", sa.String(length=100), nullable=False),
        sa.Column("notes", sa.Text(), nullable=False),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.Column("summary", sa.JSON(), nullable=False),
        sa.Column("raw_blob_id", sa.Uuid(), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["design_id"],
            ["designs.id"],
            name=op.f("fk_ltca_datasets_design_id_designs"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["project_id"],
            ["projects.id"],
            name=op.f("fk_ltca_datasets_project_id_projects"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["raw_blob_id"],
            ["array_blobs.id"],
            name=op.f("fk_ltca_datasets_raw_blob_id_array_blobs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_ltca_datasets")),
        sa.UniqueConstraint(
            "project_id",
            "design_id",
            "content_hash",
            name=op.f("uq_ltca_datasets_project_id_design_id_content_hash"),
        ),
    )
    op.create_index(
        op.f("ix_ltca_datasets_project_id"), "ltca_datasets", ["project_id"], unique=False
    )

    op.create_table(
        "studies",
        sa.Column("project_id", sa.Uuid(), nullable=False),
        sa.Column("design_id", sa.Uuid(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("idempotency_key", sa.String(length=200), nullable=True),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("cancel_requested", sa.Boolean(), nullable=False),
        sa.Column("n_runs", sa.Integer(), nullable=False),
        sa.Column("finished", sa.DateTime(timezone=True), nullable=True),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["design_id"],
            ["designs.id"],
            name=op.f("fk_studies_design_id_designs"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["project_id"],
            ["projects.id"],
            name=op.f("fk_studies_project_id_projects"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_studies")),
        sa.UniqueConstraint(
            "project_id", "idempotency_key", name=op.f("uq_studies_project_id_idempotency_key")
        ),
    )
    op.create_index(op.f("ix_studies_project_id"), "studies", ["project_id"], unique=False)

    op.create_table(
        "mesh_parameters",
        sa.Column("dataset_id", sa.Uuid(), nullable=False),
        sa.Column("model", sa.String(length=8), nullable=False),
        sa.Column("pinion_torque", sa.Float(), nullable=False),
        sa.Column("options_hash", sa.String(length=64), nullable=False),
        sa.Column("body", sa.JSON(), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["dataset_id"],
            ["ltca_datasets.id"],
            name=op.f("fk_mesh_parameters_dataset_id_ltca_datasets"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_mesh_parameters")),
        sa.UniqueConstraint(
            "dataset_id",
            "model",
            "pinion_torque",
            "options_hash",
            name=op.f("uq_mesh_parameters_dataset_id_model_pinion_torque_options_hash"),
        ),
    )
    op.create_index(
        op.f("ix_mesh_parameters_dataset_id"), "mesh_parameters", ["dataset_id"], unique=False
    )

    op.create_table(
        "runs",
        sa.Column("study_id", sa.Uuid(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("parameters", sa.JSON(), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("chunks_total", sa.Integer(), nullable=False),
        sa.Column("chunks_done", sa.Integer(), nullable=False),
        sa.Column("points_total", sa.Integer(), nullable=False),
        sa.Column("points_done", sa.Integer(), nullable=False),
        sa.Column("checkpoint", sa.JSON(), nullable=True),
        sa.Column("heartbeat_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("worker", sa.String(length=200), nullable=False),
        sa.Column("error", sa.Text(), nullable=False),
        sa.Column("summary", sa.JSON(), nullable=True),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["study_id"], ["studies.id"], name=op.f("fk_runs_study_id_studies"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_runs")),
        sa.UniqueConstraint("study_id", "index", name=op.f("uq_runs_study_id_index")),
    )
    op.create_index("ix_runs_state_heartbeat", "runs", ["state", "heartbeat_at"], unique=False)
    op.create_index(op.f("ix_runs_study_id"), "runs", ["study_id"], unique=False)

    op.create_table(
        "run_points",
        sa.Column("run_id", sa.Uuid(), nullable=False),
        sa.Column("direction", sa.String(length=16), nullable=False),
        sa.Column("point_index", sa.Integer(), nullable=False),
        sa.Column("mesh_frequency_hz", sa.Float(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("period", sa.Integer(), nullable=False),
        sa.Column("dte_rms", sa.Float(), nullable=False),
        sa.Column("dte_peak_to_peak", sa.Float(), nullable=False),
        sa.Column("angular_dte_rms", sa.Float(), nullable=False),
        sa.Column("angular_dte_peak_to_peak", sa.Float(), nullable=False),
        sa.Column("mean_force", sa.Float(), nullable=False),
        sa.Column("dynamic_force_rms", sa.Float(), nullable=False),
        sa.Column("dynamic_force_peak_to_peak", sa.Float(), nullable=False),
        sa.Column("dynamic_factor", sa.Float(), nullable=False),
        sa.Column("max_pair_force", sa.Float(), nullable=False),
        sa.Column("regime", sa.String(length=16), nullable=False),
        sa.Column("separation_fraction", sa.Float(), nullable=False),
        sa.Column("extra", sa.JSON(), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["run_id"], ["runs.id"], name=op.f("fk_run_points_run_id_runs"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_run_points")),
        sa.UniqueConstraint(
            "run_id",
            "direction",
            "point_index",
            name=op.f("uq_run_points_run_id_direction_point_index"),
        ),
    )
    op.create_index(op.f("ix_run_points_run_id"), "run_points", ["run_id"], unique=False)

    op.create_table(
        "tooth_histories",
        sa.Column("run_id", sa.Uuid(), nullable=False),
        sa.Column("direction", sa.String(length=16), nullable=False),
        sa.Column("point_index", sa.Integer(), nullable=False),
        sa.Column("pair", sa.Integer(), nullable=False),
        sa.Column("mesh_frequency_hz", sa.Float(), nullable=False),
        sa.Column("blob_id", sa.Uuid(), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["blob_id"], ["array_blobs.id"], name=op.f("fk_tooth_histories_blob_id_array_blobs")
        ),
        sa.ForeignKeyConstraint(
            ["run_id"], ["runs.id"], name=op.f("fk_tooth_histories_run_id_runs"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_tooth_histories")),
        sa.UniqueConstraint(
            "run_id",
            "direction",
            "point_index",
            "pair",
            name=op.f("uq_tooth_histories_run_id_direction_point_index_pair"),
        ),
    )
    op.create_index(op.f("ix_tooth_histories_run_id"), "tooth_histories", ["run_id"], unique=False)


def downgrade() -> None:
    op.drop_index(op.f("ix_tooth_histories_run_id"), table_name="tooth_histories")

    op.drop_table("tooth_histories")
    op.drop_index(op.f("ix_run_points_run_id"), table_name="run_points")

    op.drop_table("run_points")
    op.drop_index(op.f("ix_runs_study_id"), table_name="runs")
    op.drop_index("ix_runs_state_heartbeat", table_name="runs")

    op.drop_table("runs")
    op.drop_index(op.f("ix_mesh_parameters_dataset_id"), table_name="mesh_parameters")

    op.drop_table("mesh_parameters")
    op.drop_index(op.f("ix_studies_project_id"), table_name="studies")

    op.drop_table("studies")
    op.drop_index(op.f("ix_ltca_datasets_project_id"), table_name="ltca_datasets")

    op.drop_table("ltca_datasets")
    op.drop_table("tokens")
    op.drop_index(op.f("ix_designs_project_id"), table_name="designs")

    op.drop_table("designs")
    op.drop_table("projects")
    op.drop_index(op.f("ix_outbox_dispatched_at"), table_name="outbox")

    op.drop_table("outbox")
    op.drop_index(op.f("ix_array_blobs_sha256"), table_name="array_blobs")

    op.drop_table("array_blobs")
