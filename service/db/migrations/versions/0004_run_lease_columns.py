"""Runs hold their lease like durability analyses do: ``lease`` and ``generation`` columns.

Until 0003 a run kept its dispatch generation and its lease (``{"token", "chunk",
"generation", "worker", "since"}``) inside the ``checkpoint`` JSON, while durability analyses
had columns for both. Both job kinds now share one layout (``service.db.models.LeasedJob``):
this revision adds the two columns to ``runs``, moves each run's generation and lease token
out of its checkpoint into them, and leaves the checkpoint with what a resumed run needs
(``chunk_points``, ``states``). The lease's worker and heartbeat were already columns.

No table is rebuilt (plain ADD/DROP COLUMN): a rebuild drops ``runs``, which on a database
that enforces foreign keys deletes the points, tooth histories and analyses of every run.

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


def _offline() -> bool:
    return bool(op.get_context().as_sql)


def upgrade() -> None:
    if _offline():
        raise NotImplementedError("0004 moves values out of a JSON column row by row: run it "
                                  "online (upgrade_database), not as SQL")
    # plain ALTER TABLE ... ADD COLUMN (a constant default lets SQLite add a NOT NULL column
    # without rebuilding the table); the ORM always writes the generation itself
    op.add_column("runs", sa.Column("generation", sa.Integer(), nullable=False,
                                    server_default="1"))
    op.add_column("runs", sa.Column("lease", sa.String(length=64), nullable=True))
    bind = op.get_bind()
    for run_id, cp in bind.execute(sa.select(_runs.c.id, _runs.c.checkpoint)).all():
        old: dict[str, Any] = dict(cp or {})
        lease = old.pop("lease", None)
        generation = int(old.pop("generation", 1))
        bind.execute(sa.update(_runs).where(_runs.c.id == run_id).values(
            checkpoint=old, generation=generation,
            lease=lease.get("token") if isinstance(lease, dict) else None))
    if bind.dialect.name != "sqlite":  # SQLite would rebuild the table to drop a default
        op.alter_column("runs", "generation", existing_type=sa.Integer(), server_default=None)


def downgrade() -> None:
    if _offline():
        raise NotImplementedError("0004 moves values back into a JSON column row by row: run "
                                  "it online, not as SQL")
    bind = op.get_bind()
    rows = bind.execute(sa.select(_runs.c.id, _runs.c.checkpoint, _runs.c.generation,
                                  _runs.c.lease, _runs.c.chunks_done, _runs.c.worker)).all()
    for run_id, cp, generation, lease, chunk, worker in rows:
        old: dict[str, Any] = {**(cp or {}), "generation": generation, "lease": None}
        if lease is not None:
            old["lease"] = {"token": lease, "chunk": chunk, "generation": generation,
                            "worker": worker, "since": None}
        bind.execute(sa.update(_runs).where(_runs.c.id == run_id).values(checkpoint=old))
    # plain ALTER TABLE ... DROP COLUMN (SQLite ≥ 3.35), no table rebuild
    op.drop_column("runs", "lease")
    op.drop_column("runs", "generation")
