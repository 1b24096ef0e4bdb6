"""The database fixtures of the whole suite (a pytest plugin, registered by ``tests/conftest.py``).

Every database is real and migrated by ``upgrade_database``, as in production: a SQLite file
under a temporary directory, or a PostgreSQL database of the local server (``HYPODYN_TEST_PG``),
dropped and created once per test session. Tables are emptied before each test.

API tests (settings of :data:`~tests.kit.databases.API_SETTINGS`, database ``hypodyn_api_test``):

* ``database``: session-scoped, parametrized ``sqlite`` / ``postgresql``; ``settings``: it,
  emptied; ``app``: one app per database; ``api``: clients ``api.a`` / ``api.b`` authenticated
  as projects A and B, ``api.anon`` with no token; ``pool``: ``api`` with the embedded worker
  pool running.

Worker and submission tests (:data:`~tests.kit.databases.WORKER_SETTINGS`, database
``hypodyn_worker_test``):

* ``sqlite_database`` / ``pg_database``: session-scoped; ``db``: emptied, parametrized
  ``sqlite`` / ``pg``; ``sqlite_db`` / ``pg_db``: one kind, emptied (each of the three stops
  the embedded pool at teardown); ``submit``: ``submit(settings, spec_dict, dispatch=True,
  key=None)`` → a committed study's id.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import pytest

from service.db.migrations import upgrade_database
from service.db.session import engine_for, write_session
from service.settings import Settings
from tests.kit.api import Api
from tests.kit.databases import (
    WORKER_PG_DATABASE,
    WORKER_SETTINGS,
    add_design,
    clear_tables,
    drop_pg_database,
    make_settings,
    make_tenant,
)
from tests.kit.studies import Submit

if TYPE_CHECKING:
    from fastapi import FastAPI

# The app, its test client, submission and the embedded pool are imported by the fixtures that
# use them, so loading this plugin (every run) imports neither the web app nor the workers.

# --------------------------------------------------------------------------------------------
# API tests
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="session", params=["sqlite", "postgresql"])
def database(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
             ) -> Iterator[Settings]:
    """Settings of a migrated database of each kind, shared by the session."""
    settings = make_settings(request.param, tmp_path_factory.mktemp(request.param))
    upgrade_database(settings)
    yield settings
    if request.param == "postgresql":
        drop_pg_database(settings)
    else:
        engine_for(settings).dispose()


@pytest.fixture()
def settings(database: Settings) -> Settings:
    """The session's database, emptied."""
    clear_tables(database)
    return database


@pytest.fixture(scope="session")
def app(database: Settings) -> FastAPI:
    """One app per database (building the routes' validators takes a while)."""
    from service.api.app import create_app

    return create_app(database)


@pytest.fixture()
def api(settings: Settings, app: FastAPI) -> Iterator[Api]:
    from fastapi.testclient import TestClient

    ta, tb = make_tenant(settings, "alpha"), make_tenant(settings, "beta")
    base = "http://testserver/api/v1"
    with (TestClient(app, base_url=base, headers={"Authorization": f"Bearer {ta.token}"}) as a,
          TestClient(app, base_url=base, headers={"Authorization": f"Bearer {tb.token}"}) as b,
          TestClient(app, base_url=base) as anon):
        yield Api(settings, a, b, anon, ta, tb)


@pytest.fixture()
def pool(api: Api) -> Iterator[Api]:
    """``api`` with the embedded worker pool running on its database (stopped afterwards)."""
    from worker.embedded import start_embedded_pool, stop_embedded_pool

    start_embedded_pool(api.settings)
    yield api
    stop_embedded_pool()


# --------------------------------------------------------------------------------------------
# Worker and submission tests
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def pg_database(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    """Settings of the migrated PostgreSQL test database (recreated per session)."""
    settings = make_settings("postgresql", tmp_path_factory.mktemp("pg"), WORKER_PG_DATABASE,
                             WORKER_SETTINGS)
    upgrade_database(settings)
    yield settings
    engine_for(settings).dispose()


@pytest.fixture(scope="session")
def sqlite_database(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    settings = make_settings("sqlite", tmp_path_factory.mktemp("sqlite"),
                             options=WORKER_SETTINGS)
    upgrade_database(settings)
    yield settings
    engine_for(settings).dispose()


@pytest.fixture(params=["sqlite", "pg"])
def db(request: pytest.FixtureRequest) -> Iterator[Settings]:
    """Empty migrated database settings, once per kind."""
    from worker.embedded import stop_embedded_pool

    settings: Settings = request.getfixturevalue(f"{request.param}_database")
    clear_tables(settings)
    yield settings
    stop_embedded_pool()


@pytest.fixture()
def sqlite_db(sqlite_database: Settings) -> Iterator[Settings]:
    from worker.embedded import stop_embedded_pool

    clear_tables(sqlite_database)
    yield sqlite_database
    stop_embedded_pool()


@pytest.fixture()
def pg_db(pg_database: Settings) -> Iterator[Settings]:
    from worker.embedded import stop_embedded_pool

    clear_tables(pg_database)
    yield pg_database
    stop_embedded_pool()


@pytest.fixture()
def submit() -> Submit:
    """``submit(settings, spec_dict, dispatch=True)``: a committed study's id (dispatched)."""
    from service.db import models
    from service.outbox import dispatch_pending
    from service.studies import submit_study
    from service.study_spec import StudySpec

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
