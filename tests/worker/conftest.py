"""Worker test fixtures: real databases (a SQLite file, the local PostgreSQL database
``hypodyn_worker_test``), migrated once per session and emptied before each test."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from typing import Any

import pytest
from worker_helpers import (
    PG_SERVER,
    PG_URL,
    TEST_SETTINGS,
    Submit,
    add_design,
    empty_tables,
    pg_available,
    recreate_pg,
)

from service.db import models
from service.db.migrations import upgrade_database
from service.db.session import engine_for, write_session
from service.outbox import dispatch_pending
from service.settings import Settings
from service.studies import submit_study
from service.study_spec import StudySpec
from worker.embedded import stop_embedded_pool


@pytest.fixture(scope="session")
def pg_database(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    """Settings of the migrated PostgreSQL test database (recreated per session)."""
    if not pg_available():
        pytest.fail(f"PostgreSQL not reachable at {PG_SERVER}")
    recreate_pg()
    settings = Settings(data_dir=tmp_path_factory.mktemp("pg"), database_url=PG_URL,
                        **TEST_SETTINGS)
    upgrade_database(settings)
    yield settings
    engine_for(settings).dispose()


@pytest.fixture(scope="session")
def sqlite_database(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("sqlite"), database_url=None,
                        **TEST_SETTINGS)
    upgrade_database(settings)
    yield settings
    engine_for(settings).dispose()


@pytest.fixture(params=["sqlite", "pg"])
def db(request: pytest.FixtureRequest) -> Iterator[Settings]:
    """Empty migrated database settings, once per kind."""
    settings: Settings = request.getfixturevalue(f"{request.param}_database")
    empty_tables(settings)
    yield settings
    stop_embedded_pool()


@pytest.fixture()
def sqlite_db(sqlite_database: Settings) -> Iterator[Settings]:
    empty_tables(sqlite_database)
    yield sqlite_database
    stop_embedded_pool()


@pytest.fixture()
def pg_db(pg_database: Settings) -> Iterator[Settings]:
    empty_tables(pg_database)
    yield pg_database
    stop_embedded_pool()


@pytest.fixture()
def submit() -> Submit:
    """``submit(settings, spec_dict, dispatch=True)``: a committed study's id (dispatched)."""

    def run(settings: Settings, spec: dict[str, Any], dispatch: bool = True,
            key: str | None = None) -> uuid.UUID:
        project_id, design_id = add_design(settings)
        with write_session(settings) as session:
            design = session.get_one(models.Design, design_id)
            study = submit_study(session, project_id=project_id, design=design,
                                 spec=StudySpec.model_validate(spec), idempotency_key=key,
                                 chunk_points=settings.sweep_chunk_points)
            study_id = study.id
        if dispatch:
            dispatch_pending(settings)
        return study_id

    return run


