"""Migrations: upgrade_database on an empty database creates exactly the schema of
service/db/models.py, on SQLite and on PostgreSQL; it is idempotent and reversible."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from service.db.migrations import alembic_config, upgrade_database
from service.db.models import Base
from service.db.session import engine_for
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
