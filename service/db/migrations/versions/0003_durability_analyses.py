"""Durability analyses of runs and studies, their per-tooth damage and their K_v points.

Generated from service/db/models.py (autogenerate against a 0002 database), then reviewed:
three new tables, no change to existing ones, so no batch mode is needed on SQLite.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | Sequence[str] | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _base() -> list[sa.Column[object]]:
    """The columns every table has (``Base``): id and creation time."""
    return [sa.Column("id", sa.Uuid(), nullable=False),
            sa.Column("created", sa.DateTime(timezone=True), nullable=False)]


def upgrade() -> None:
    op.create_table(
        "durability_analyses",
        sa.Column("project_id", sa.Uuid(), nullable=False),
        sa.Column("study_id", sa.Uuid(), nullable=False),
        sa.Column("run_id", sa.Uuid(), nullable=True),
        sa.Column("scope", sa.String(length=8), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("generation", sa.Integer(), nullable=False),
        sa.Column("lease", sa.String(length=64), nullable=True),
        sa.Column("heartbeat_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("worker", sa.String(length=200), nullable=False),
        sa.Column("error", sa.Text(), nullable=False),
        sa.Column("summary", sa.JSON(), nullable=True),
        sa.Column("provenance", sa.JSON(), nullable=True),
        *_base(),
        sa.ForeignKeyConstraint(["project_id"], ["projects.id"], ondelete="CASCADE",
                                name=op.f("fk_durability_analyses_project_id_projects")),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], ondelete="CASCADE",
                                name=op.f("fk_durability_analyses_run_id_runs")),
        sa.ForeignKeyConstraint(["study_id"], ["studies.id"], ondelete="CASCADE",
                                name=op.f("fk_durability_analyses_study_id_studies")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_durability_analyses")),
    )
    for column in ("project_id", "run_id", "study_id"):
        op.create_index(op.f(f"ix_durability_analyses_{column}"), "durability_analyses",
                        [column], unique=False)
    op.create_index("ix_durability_analyses_state_heartbeat", "durability_analyses",
                    ["state", "heartbeat_at"], unique=False)

    op.create_table(
        "durability_damage",
        sa.Column("analysis_id", sa.Uuid(), nullable=False),
        sa.Column("miner", sa.String(length=16), nullable=False),
        sa.Column("member", sa.String(length=8), nullable=False),
        sa.Column("flank", sa.String(length=8), nullable=False),
        sa.Column("mode", sa.String(length=8), nullable=False),
        sa.Column("tooth", sa.Integer(), nullable=False),
        sa.Column("passes_per_block", sa.Float(), nullable=False),
        sa.Column("cycles_per_block", sa.Float(), nullable=False),
        sa.Column("main_cycles_per_block", sa.Float(), nullable=False),
        sa.Column("max_force_n", sa.Float(), nullable=False),
        sa.Column("max_stress_pa", sa.Float(), nullable=False),
        sa.Column("static_strength_pa", sa.Float(), nullable=True),
        sa.Column("static_ok", sa.Boolean(), nullable=False),
        sa.Column("damage_per_block", sa.Float(), nullable=False),
        sa.Column("life_blocks", sa.Float(), nullable=True),
        sa.Column("life_h", sa.Float(), nullable=True),
        sa.Column("safety_factor", sa.Float(), nullable=True),
        sa.Column("required_life_h", sa.Float(), nullable=False),
        sa.Column("stress_factor", sa.Float(), nullable=False),
        sa.Column("stress_factor_source", sa.String(length=200), nullable=False),
        sa.Column("sn_knee_stress_pa", sa.Float(), nullable=False),
        sa.Column("sn_knee_cycles", sa.Float(), nullable=False),
        sa.Column("sn_slope", sa.Float(), nullable=False),
        sa.Column("sn_slope_below_knee", sa.Float(), nullable=True),
        sa.Column("critical_damage", sa.Float(), nullable=False),
        sa.Column("block_duration_s", sa.Float(), nullable=False),
        sa.Column("wear_depth_per_block_m", sa.Float(), nullable=True),
        *_base(),
        sa.ForeignKeyConstraint(
            ["analysis_id"], ["durability_analyses.id"], ondelete="CASCADE",
            name=op.f("fk_durability_damage_analysis_id_durability_analyses")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_durability_damage")),
        sa.UniqueConstraint(
            "analysis_id", "miner", "member", "flank", "mode", "tooth",
            name=op.f("uq_durability_damage_analysis_id_miner_member_flank_mode_tooth")),
    )
    op.create_index(op.f("ix_durability_damage_analysis_id"), "durability_damage",
                    ["analysis_id"], unique=False)

    op.create_table(
        "durability_kv",
        sa.Column("analysis_id", sa.Uuid(), nullable=False),
        sa.Column("run_id", sa.Uuid(), nullable=False),
        sa.Column("direction", sa.String(length=16), nullable=False),
        sa.Column("point_index", sa.Integer(), nullable=False),
        sa.Column("label", sa.String(length=200), nullable=False),
        sa.Column("mesh_frequency_hz", sa.Float(), nullable=False),
        sa.Column("pinion_speed_rpm", sa.Float(), nullable=False),
        sa.Column("pinion_torque", sa.Float(), nullable=False),
        sa.Column("dynamic_factor", sa.Float(), nullable=True),
        sa.Column("contact_loss", sa.Boolean(), nullable=False),
        sa.Column("tooth_contact_loss", sa.Boolean(), nullable=False),
        sa.Column("regime", sa.String(length=16), nullable=False),
        sa.Column("tooth_history_ids", sa.JSON(), nullable=False),
        *_base(),
        sa.ForeignKeyConstraint(
            ["analysis_id"], ["durability_analyses.id"], ondelete="CASCADE",
            name=op.f("fk_durability_kv_analysis_id_durability_analyses")),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], ondelete="CASCADE",
                                name=op.f("fk_durability_kv_run_id_runs")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_durability_kv")),
        sa.UniqueConstraint(
            "analysis_id", "run_id", "direction", "point_index",
            name=op.f("uq_durability_kv_analysis_id_run_id_direction_point_index")),
    )
    op.create_index(op.f("ix_durability_kv_analysis_id"), "durability_kv", ["analysis_id"],
                    unique=False)


def downgrade() -> None:
    op.drop_index(op.f("ix_durability_kv_analysis_id"), table_name="durability_kv")
    op.drop_table("durability_kv")
    op.drop_index(op.f("ix_durability_damage_analysis_id"), table_name="durability_damage")
    op.drop_table("durability_damage")
    op.drop_index("ix_durability_analyses_state_heartbeat", table_name="durability_analyses")
    for column in ("study_id", "run_id", "project_id"):
        op.drop_index(op.f(f"ix_durability_analyses_{column}"), table_name="durability_analyses")
    op.drop_table("durability_analyses")
