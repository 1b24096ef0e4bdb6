"""Runs hold their lease like durability analyses do: ``lease`` and ``generation`` columns.

Until 0003 a run kept its dispatch generation and its lease (``{"token", "chunk",
"generation", "worker", "since"}``) inside the ``checkpoint`` JSON, while durability analyses
had columns for both. Both job kinds now share one layout (``service.db.models.LeasedJob``):
this revision adds the two columns to ``runs``, moves each run's generation and lease token
out of its checkpoint into them, and leaves the checkpoint with what a resumed run needs
(``chunk_points``, ``states``). The lease's worker and heartbeat were already columns.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | Sequence[str] | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_runs = sa.table("runs", sa.column("id", sa.Uuid()), sa.column("checkpoint", sa.JSON()),
                 sa.column("generation", sa.Integer()), sa.column("lease", sa.String(64)),
                 sa.column("chunks_done", sa.Integer()), sa.column("worker", sa.String(200)))


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("generation", sa.Integer(), nullable=False,
                                   server_default=sa.text("1")))
        batch.add_column(sa.Column("lease", sa.String(length=64), nullable=True))
    bind = op.get_bind()
    for run_id, cp in bind.execute(sa.select(_runs.c.id, _runs.c.checkpoint)).all():
        old: dict[str, Any] = dict(cp or {})
        lease = old.pop("lease", None)
        generation = int(old.pop("generation", 1))
        bind.execute(sa.update(_runs).where(_runs.c.id == run_id).values(
            checkpoint=old, generation=generation,
            lease=lease.get("token") if isinstance(lease, dict) else None))
    with op.batch_alter_table("runs") as batch:
        batch.alter_column("generation", existing_type=sa.Integer(), server_default=None)


def downgrade() -> None:
    bind = op.get_bind()
    rows = bind.execute(sa.select(_runs.c.id, _runs.c.checkpoint, _runs.c.generation,
                                  _runs.c.lease, _runs.c.chunks_done, _runs.c.worker)).all()
    for run_id, cp, generation, lease, chunk, worker in rows:
        old: dict[str, Any] = {**(cp or {}), "generation": generation, "lease": None}
        if lease is not None:
            old["lease"] = {"token": lease, "chunk": chunk, "generation": generation,
                            "worker": worker, "since": None}
        bind.execute(sa.update(_runs).where(_runs.c.id == run_id).values(checkpoint=old))
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("lease")
        batch.drop_column("generation")
