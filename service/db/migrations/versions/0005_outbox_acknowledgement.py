"""Outbox rows know their task id and when a claim acknowledged them.

The reaper reconciles the database with the broker (docs/reliability.md §2.4): a row that was
dispatched, never acknowledged by a worker's claim, and whose message the broker no longer
holds was lost, so its job is sent again. For that each row keeps the deterministic
``task_id`` of its message and an ``acked_at`` time. Rows written before this revision get
their task id from their payload and count as acknowledged when dispatched (their jobs are
covered by the reaper's check of live jobs without a pending message).

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | Sequence[str] | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_outbox = sa.table("outbox", sa.column("id", sa.Uuid()), sa.column("task", sa.String(100)),
                   sa.column("payload", sa.JSON()), sa.column("task_id", sa.String(200)),
                   sa.column("dispatched_at", sa.DateTime(timezone=True)),
                   sa.column("acked_at", sa.DateTime(timezone=True)))
#: The task-id formats of revision 0004's tasks (service.outbox.TASKS at the time).
_ID_FORMATS = {"hypodyn.run_chunk": "{run_id}:{chunk}:{attempt}",
               "hypodyn.durability": "{analysis_id}:durability:{attempt}"}


def upgrade() -> None:
    # plain ADD COLUMN (a constant default lets SQLite add a NOT NULL column in place)
    op.add_column("outbox", sa.Column("task_id", sa.String(length=200), nullable=False,
                                      server_default=""))
    op.add_column("outbox", sa.Column("acked_at", sa.DateTime(timezone=True), nullable=True))
    if not op.get_context().as_sql:
        bind = op.get_bind()
        rows = bind.execute(sa.select(_outbox.c.id, _outbox.c.task, _outbox.c.payload,
                                      _outbox.c.dispatched_at)).all()
        for row_id, task, payload, dispatched in rows:
            try:
                task_id = _ID_FORMATS[task].format(**(payload or {}))
            except (KeyError, IndexError):
                task_id = ""
            bind.execute(sa.update(_outbox).where(_outbox.c.id == row_id).values(
                task_id=task_id, acked_at=dispatched))
    if op.get_context().dialect.name != "sqlite":
        op.alter_column("outbox", "task_id", existing_type=sa.String(200), server_default=None)
    op.create_index("ix_outbox_task_id", "outbox", ["task_id"])
    op.create_index("ix_outbox_dispatched_at_acked_at", "outbox", ["dispatched_at", "acked_at"])


def downgrade() -> None:
    op.drop_index("ix_outbox_dispatched_at_acked_at", table_name="outbox")
    op.drop_index("ix_outbox_task_id", table_name="outbox")
    op.drop_column("outbox", "acked_at")
    op.drop_column("outbox", "task_id")
