"""API test fixtures: every test runs on SQLite (a temporary file) and on the local PostgreSQL
(a dedicated database, recreated per test session), with the tables emptied before each test.

The schema comes from the Alembic migrations (``upgrade_database``), as in production. Two
projects, A and B, each have a token; ``api.a`` / ``api.b`` are clients authenticated as them
and ``api.anon`` sends no token. Helpers live in ``tests/api/support.py``.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.db.migrations import upgrade_database
from service.db.session import engine_for
from service.settings import Settings
from tests.api.support import Api, clear_tables, drop_pg_database, make_settings, make_tenant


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
    return create_app(database)


@pytest.fixture()
def api(settings: Settings, app: FastAPI) -> Iterator[Api]:
    ta, tb = make_tenant(settings, "alpha"), make_tenant(settings, "beta")
    base = "http://testserver/api/v1"
    with (TestClient(app, base_url=base, headers={"Authorization": f"Bearer {ta.token}"}) as a,
          TestClient(app, base_url=base, headers={"Authorization": f"Bearer {tb.token}"}) as b,
          TestClient(app, base_url=base) as anon):
        yield Api(settings, a, b, anon, ta, tb)
