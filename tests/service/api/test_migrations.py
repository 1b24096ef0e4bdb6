"""Migrations: upgrade_database on an empty database creates exactly the schema of
service/db/models.py, on SQLite and on PostgreSQL; it is idempotent and reversible; and a
migration of a populated database moves its data and loses no row."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect, text

from service.db import models
from service.db.migrations import alembic_config, upgrade_database
from service.db.models import Base
from service.db.session import engine_for, session_factory
from service.settings import Settings
from tests.kit.databases import drop_pg_database, make_settings

pytestmark = pytest.mark.integration


@pytest.fixture(params=["sqlite", "postgresql"])
def empty(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Settings]:
    settings = make_settings(request.param, tmp_path, database="hypodyn_migrations_test")
    yield settings
    if request.param == "postgresql":
        drop_pg_database(settings)
    else:
        engine_for(settings).dispose()


def _diff(settings: Settings) -> list[object]:
    with engine_for(settings).connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": True})
        return list(compare_metadata(context, Base.metadata))


def test_upgrade_creates_the_schema_of_the_models(empty: Settings) -> None:
    upgrade_database(empty)
    tables = set(inspect(engine_for(empty)).get_table_names())
    assert tables == {t.name for t in Base.metadata.sorted_tables} | {"alembic_version"}
    assert _diff(empty) == []
    command.check(alembic_config(empty))  # raises if autogenerate would emit anything


def test_upgrade_is_idempotent_and_downgrade_reverses_it(empty: Settings) -> None:
    upgrade_database(empty)
    upgrade_database(empty)
    command.downgrade(alembic_config(empty), "base")
    assert set(inspect(engine_for(empty)).get_table_names()) <= {"alembic_version"}
    upgrade_database(empty)
    assert _diff(empty) == []


def _populate_at_0003(settings: Settings) -> dict[str, uuid.UUID]:
    """A database at revision 0003 holding a run in flight (its lease and generation in the
    checkpoint, as 0003 kept them), a finished run with a point and a tooth history, and a
    durability analysis of that run: rows in every table that references ``runs``."""
    command.upgrade(alembic_config(settings), "0003")
    ids = {k: uuid.uuid4() for k in ("project", "design", "study", "live", "done", "blob",
                                     "analysis")}
    now = datetime.now(UTC)
    with engine_for(settings).begin() as conn:
        def insert(table: str, **values: object) -> None:
            """A row through the column types of the models (the same at 0003 for these)."""
            values = {"created": now, **values}
            types = Base.metadata.tables[table].c
            rows = sa.table(table, *(sa.column(c, types[c].type) for c in values))
            conn.execute(sa.insert(rows).values(**values))

        insert("projects", id=ids["project"], name="migrated")
        insert("designs", id=ids["design"], project_id=ids["project"], name="d",
               content_hash="h", body={})
        insert("studies", id=ids["study"], project_id=ids["project"], design_id=ids["design"],
               name="s", spec={}, state="running", cancel_requested=False, n_runs=2)
        run = {"study_id": ids["study"], "parameters": {}, "chunks_total": 2,
               "points_total": 4, "worker": "host:7/MainThread", "error": ""}
        insert("runs", id=ids["live"], index=0, state="running", attempts=2, chunks_done=1,
               points_done=2, checkpoint={
                   "chunk_points": 2, "generation": 3, "states": {"up": [0.0] * 28},
                   "lease": {"token": "tok", "chunk": 1, "generation": 3,
                             "worker": "host:7/MainThread", "since": now.isoformat()}},
               **run)
        insert("runs", id=ids["done"], index=1, state="succeeded", attempts=1, chunks_done=2,
               points_done=4, checkpoint={"chunk_points": 2, "generation": 1, "states": {},
                                          "lease": None}, **run)
        insert("run_points", id=uuid.uuid4(), run_id=ids["done"], direction="up",
               point_index=0, mesh_frequency_hz=500.0, status="periodic", period=1,
               regime="no_impact", extra={})
        insert("array_blobs", id=ids["blob"], sha256="0" * 64, dtype="float64", shape=[0, 4],
               units="", codec="zlib", nbytes=0, data=b"")
        insert("tooth_histories", id=uuid.uuid4(), run_id=ids["done"], direction="up",
               point_index=0, pair=0, mesh_frequency_hz=500.0, blob_id=ids["blob"])
        insert("durability_analyses", id=ids["analysis"], project_id=ids["project"],
               study_id=ids["study"], run_id=ids["done"], scope="run", spec={},
               state="succeeded", attempts=1, generation=1, worker="", error="")
    return ids


def _counts(settings: Settings) -> dict[str, int]:
    with engine_for(settings).connect() as conn:
        return {t: int(conn.execute(text(f"SELECT count(*) FROM {t}")).scalar_one())
                for t in ("runs", "run_points", "tooth_histories", "durability_analyses")}


def test_0004_moves_the_run_leases_into_columns_and_back_losing_no_row(empty: Settings
                                                                       ) -> None:
    """The lease token and the generation leave the checkpoint for columns (and come back on
    downgrade), and no row of a table referencing ``runs`` is lost either way: a SQLite table
    rebuild with foreign keys on would delete them through ON DELETE CASCADE."""
    ids = _populate_at_0003(empty)
    before = _counts(empty)
    assert before == {"runs": 2, "run_points": 1, "tooth_histories": 1, "durability_analyses": 1}
    upgrade_database(empty)
    assert _counts(empty) == before
    with session_factory(empty)() as session:
        live = session.get_one(models.Run, ids["live"])
        done = session.get_one(models.Run, ids["done"])
    assert (live.generation, live.lease) == (3, "tok")
    assert (done.generation, done.lease) == (1, None)
    assert live.checkpoint == {"chunk_points": 2, "states": {"up": [0.0] * 28}}
    assert _diff(empty) == []

    command.downgrade(alembic_config(empty), "0003")
    assert _counts(empty) == before
    runs = sa.table("runs", sa.column("id", sa.Uuid()), sa.column("checkpoint", sa.JSON()))
    with engine_for(empty).connect() as conn:
        restored = conn.execute(sa.select(runs.c.checkpoint).where(
            runs.c.id == ids["live"])).scalar_one()
    assert restored["generation"] == 3 and restored["lease"]["token"] == "tok"
    assert restored["lease"]["chunk"] == 1 and restored["lease"]["worker"] == "host:7/MainThread"
