"""Helpers of the API tests: test databases on SQLite and PostgreSQL, row counts, tenants."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import psycopg
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

from service.auth import create_project, create_token
from service.db.models import Base
from service.db.session import engine_for, write_session
from service.settings import Settings

#: Server of the local PostgreSQL (trust auth); HYPODYN_TEST_PG overrides it.
PG_SERVER = os.environ.get("HYPODYN_TEST_PG", "postgresql://postgres@127.0.0.1:5432")
PG_DATABASE = "hypodyn_api_test"
#: A small upload limit keeps the 413 tests fast (the built-in LTCA CSV is about 230 kB).
UPLOAD_LIMIT = 1_000_000


def pg_available() -> bool:
    try:
        with psycopg.connect(f"{PG_SERVER}/postgres", connect_timeout=2):
            return True
    except psycopg.OperationalError:
        return False


def recreate_pg_database(name: str) -> str:
    """Drop and create database ``name``; its SQLAlchemy URL."""
    with psycopg.connect(f"{PG_SERVER}/postgres", autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        conn.execute(f'CREATE DATABASE "{name}"')
    return f"{PG_SERVER}/{name}"


def drop_pg_database(settings: Settings) -> None:
    engine_for(settings).dispose()
    name = settings.database.rsplit("/", 1)[1]
    with psycopg.connect(f"{PG_SERVER}/postgres", autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def make_settings(kind: str, data_dir: Path, database: str = PG_DATABASE) -> Settings:
    """Settings for an empty database of ``kind`` (sqlite or postgresql)."""
    url = None
    if kind == "postgresql":
        if not pg_available():
            pytest.fail(f"PostgreSQL not reachable at {PG_SERVER}")
        url = recreate_pg_database(database)
    return Settings(data_dir=data_dir, database_url=url, broker_url=None,
                    max_upload_bytes=UPLOAD_LIMIT, embedded_workers=1)


def clear_tables(settings: Settings) -> None:
    """Delete every row, children first (faster than TRUNCATE on a few small tables)."""
    with write_session(settings) as session:
        for table in reversed(Base.metadata.sorted_tables):
            session.execute(table.delete())


def row_counts(settings: Settings) -> dict[str, int]:
    """Rows per table: compared before and after a rejected request."""
    with write_session(settings) as session:
        return {t.name: int(session.execute(
            text(f"SELECT count(*) FROM {t.name}")).scalar_one())
            for t in Base.metadata.sorted_tables}


@dataclass
class Tenant:
    project_id: object
    token: str


@dataclass
class Api:
    """Clients of one app: ``a`` and ``b`` authenticated as projects A and B."""

    settings: Settings
    a: TestClient
    b: TestClient
    anon: TestClient
    tenant_a: Tenant
    tenant_b: Tenant


def make_tenant(settings: Settings, name: str) -> Tenant:
    with write_session(settings) as session:
        project = create_project(session=session, name=name)
        _, token = create_token(session=session, project=project, label="tests")
        return Tenant(project.id, token)
