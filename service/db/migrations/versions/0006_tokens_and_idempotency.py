"""Tokens get a scope, an expiry and a last-used time; one table of Idempotency-Key answers.

``tokens.scope`` is ``read-write`` (every existing token) or ``read-only``;
``tokens.expires_at`` (NULL: never) and ``tokens.last_used_at`` are UTC times.
``idempotency_records`` holds, per project and key, the request a creating POST was
(method, path, request hash) and the answer it got, replayed to retries
(``service.idempotency``). Studies keep their ``idempotency_key`` column for display; keys of
studies submitted before this revision have no record, so a retry of such a request after the
upgrade meets the studies' unique key (409) instead of a replay.

Plain ADD COLUMN and CREATE TABLE: nothing is rebuilt.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-17
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | Sequence[str] | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # a constant default lets SQLite add a NOT NULL column in place; the ORM always writes it
    op.add_column("tokens", sa.Column("scope", sa.String(length=16), nullable=False,
                                      server_default="read-write"))
    op.add_column("tokens", sa.Column("expires_at", sa.DateTime(timezone=True), nullable=True))
    op.add_column("tokens", sa.Column("last_used_at", sa.DateTime(timezone=True),
                                      nullable=True))
    if op.get_context().dialect.name != "sqlite":  # SQLite would rebuild the table
        op.alter_column("tokens", "scope", existing_type=sa.String(16), server_default=None)
    op.create_table(
        "idempotency_records",
        sa.Column("project_id", sa.Uuid(), nullable=False),
        sa.Column("key", sa.String(length=200), nullable=False),
        sa.Column("method", sa.String(length=8), nullable=False),
        sa.Column("path", sa.String(length=500), nullable=False),
        sa.Column("request_hash", sa.String(length=64), nullable=False),
        sa.Column("status_code", sa.Integer(), nullable=True),
        sa.Column("response", sa.JSON(), nullable=True),
        sa.Column("id", sa.Uuid(), nullable=False),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["project_id"], ["projects.id"],
                                name=op.f("fk_idempotency_records_project_id_projects"),
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_idempotency_records")),
        sa.UniqueConstraint("project_id", "key",
                            name=op.f("uq_idempotency_records_project_id_key")),
    )


def downgrade() -> None:
    op.drop_table("idempotency_records")
    # plain ALTER TABLE ... DROP COLUMN (SQLite ≥ 3.35), no table rebuild
    op.drop_column("tokens", "last_used_at")
    op.drop_column("tokens", "expires_at")
    op.drop_column("tokens", "scope")
