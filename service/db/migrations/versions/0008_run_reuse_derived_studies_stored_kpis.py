"""Run reuse, derived studies, stored figures of merit, filterable run parameters.

``runs.content_key`` is the SHA-256 of what a run's results depend on, ``runs.reused_from``
the succeeded run whose results it copied; ``studies.parent_id`` the study a study was derived
from. ``run_kpis`` holds each run's figures of merit as columns, ``run_parameters`` each run's
parameter values as rows (both filterable and sortable in SQL, unlike the JSON columns).

Two CREATE TABLEs; the foreign keys of the new ``runs`` and ``studies`` columns make SQLite
rebuild those two tables (batch mode), which hold one row per run or study, not per point.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | Sequence[str] | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "run_kpis",
        sa.Column("run_id", sa.Uuid(), nullable=False),
        sa.Column("study_id", sa.Uuid(), nullable=False),
        sa.Column("max_dte_rms", sa.Float(), nullable=True),
        sa.Column("max_dte_rms_hz", sa.Float(), nullable=True),
        sa.Column("max_dte_peak_to_peak", sa.Float(), nullable=True),
        sa.Column("max_dte_peak_to_peak_hz", sa.Float(), nullable=True),
        sa.Column("max_dynamic_force_rms", sa.Float(), nullable=True),
        sa.Column("max_dynamic_factor", sa.Float(), nullable=True),
        sa.Column("max_pair_force", sa.Float(), nullable=True),
        sa.Column("max_separation_fraction", sa.Float(), nullable=True),
        sa.Column("contact_loss", sa.Boolean(), nullable=False),
        sa.Column("contact_loss_low_hz", sa.Float(), nullable=True),
        sa.Column("contact_loss_high_hz", sa.Float(), nullable=True),
        sa.Column("jumps", sa.Integer(), nullable=False),
        sa.Column("hysteresis_width_hz", sa.Float(), nullable=False),
        sa.Column("points", sa.Integer(), nullable=False),
        sa.Column("points_not_periodic", sa.Integer(), nullable=False),
        sa.Column("min_safety_factor_bending", sa.Float(), nullable=True),
        sa.Column("min_safety_factor_contact", sa.Float(), nullable=True),
        sa.Column("max_damage_per_block", sa.Float(), nullable=True),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["run_id"], ["runs.id"], name=op.f("fk_run_kpis_run_id_runs"), ondelete="CASCADE"
        ),
        sa.ForeignKeyConstraint(
            ["study_id"],
            ["studies.id"],
            name=op.f("fk_run_kpis_study_id_studies"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_run_kpis")),
        sa.UniqueConstraint("run_id", name=op.f("uq_run_kpis_run_id")),
    )
    with op.batch_alter_table("run_kpis", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_run_kpis_study_id"), ["study_id"], unique=False)

    op.create_table(
        "run_parameters",
        sa.Column("run_id", sa.Uuid(), nullable=False),
        sa.Column("study_id", sa.Uuid(), nullable=False),
        sa.Column("path", sa.String(length=200), nullable=False),
        sa.Column("value", sa.Float(), nullable=False),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["run_id"], ["runs.id"], name=op.f("fk_run_parameters_run_id_runs"), ondelete="CASCADE"
        ),
        sa.ForeignKeyConstraint(
            ["study_id"],
            ["studies.id"],
            name=op.f("fk_run_parameters_study_id_studies"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_run_parameters")),
        sa.UniqueConstraint("run_id", "path", name=op.f("uq_run_parameters_run_id_path")),
    )
    with op.batch_alter_table("run_parameters", schema=None) as batch_op:
        batch_op.create_index("ix_run_parameters_study_path", ["study_id", "path"], unique=False)

    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("content_key", sa.String(length=64), nullable=True))
        batch_op.add_column(sa.Column("reused_from", sa.Uuid(), nullable=True))
        batch_op.create_index(batch_op.f("ix_runs_content_key"), ["content_key"], unique=False)
        batch_op.create_foreign_key(
            batch_op.f("fk_runs_reused_from_runs"),
            "runs",
            ["reused_from"],
            ["id"],
            ondelete="SET NULL",
        )

    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.add_column(sa.Column("parent_id", sa.Uuid(), nullable=True))
        batch_op.create_foreign_key(
            batch_op.f("fk_studies_parent_id_studies"),
            "studies",
            ["parent_id"],
            ["id"],
            ondelete="SET NULL",
        )


def downgrade() -> None:
    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("fk_studies_parent_id_studies"), type_="foreignkey")
        batch_op.drop_column("parent_id")

    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("fk_runs_reused_from_runs"), type_="foreignkey")
        batch_op.drop_index(batch_op.f("ix_runs_content_key"))
        batch_op.drop_column("reused_from")
        batch_op.drop_column("content_key")

    with op.batch_alter_table("run_parameters", schema=None) as batch_op:
        batch_op.drop_index("ix_run_parameters_study_path")

    op.drop_table("run_parameters")
    with op.batch_alter_table("run_kpis", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_run_kpis_study_id"))

    op.drop_table("run_kpis")
