"""Point summaries may be NULL: a non-finite solver value (e.g. K_v at zero mean force).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

COLUMNS = ("dte_rms", "dte_peak_to_peak", "angular_dte_rms", "angular_dte_peak_to_peak",
           "mean_force", "dynamic_force_rms", "dynamic_force_peak_to_peak", "dynamic_factor",
           "max_pair_force", "separation_fraction")


def upgrade() -> None:
    with op.batch_alter_table("run_points") as batch:
        for name in COLUMNS:
            batch.alter_column(name, existing_type=sa.Float(), nullable=True)


def downgrade() -> None:
    with op.batch_alter_table("run_points") as batch:
        for name in COLUMNS:
            batch.alter_column(name, existing_type=sa.Float(), nullable=False)
