"""Test databases on SQLite (a temporary file) and on the local PostgreSQL (a dedicated database
per suite area, dropped and created per test session), their settings, emptying tables, row
counts, and the rows most tests start from: projects with a token (tenants) and designs.

The PostgreSQL server comes from ``HYPODYN_TEST_PG`` (default: the local server, trust auth).
Migrating is :func:`service.db.migrations.upgrade_database`, as in production.
"""

from __future__ import annotations

import os
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psycopg
import pytest
from sqlalchemy import func, select, text

from service import repository
from service.auth import create_project, create_token
from service.db import models
from service.db.models import Base
from service.db.session import engine_for, session_factory, write_session
from service.settings import Settings
from solver.reference import reference_design

#: Server of the local PostgreSQL (trust auth); HYPODYN_TEST_PG overrides it.
PG_SERVER = os.environ.get("HYPODYN_TEST_PG", "postgresql://postgres@127.0.0.1:5432")
#: Appended to the database names below (HYPODYN_TEST_PG_SUFFIX, default none), so that test
#: runs sharing one PostgreSQL server at the same time do not drop each other's databases.
PG_SUFFIX = os.environ.get("HYPODYN_TEST_PG_SUFFIX", "")
#: PostgreSQL databases of the suite areas (each dropped and created when first used).
API_PG_DATABASE = "hypodyn_api_test" + PG_SUFFIX
WORKER_PG_DATABASE = "hypodyn_worker_test" + PG_SUFFIX
MIGRATIONS_PG_DATABASE = "hypodyn_migrations_test" + PG_SUFFIX

#: A small upload limit keeps the 413 tests fast (the built-in LTCA CSV is about 230 kB).
UPLOAD_LIMIT = 1_000_000
#: Settings of the API tests: no broker, one embedded worker, the small upload limit.
API_SETTINGS: dict[str, Any] = {"broker_url": None, "max_upload_bytes": UPLOAD_LIMIT,
                                "embedded_workers": 1}
#: Settings of the worker tests: small chunks, a fast reaper.
WORKER_SETTINGS: dict[str, Any] = {"broker_url": None, "sweep_chunk_points": 2,
                                   "embedded_workers": 2, "reaper_interval_s": 0.2,
                                   "heartbeat_timeout_s": 30.0, "max_attempts": 3}


# --------------------------------------------------------------------------------------------
# Databases and settings
# --------------------------------------------------------------------------------------------


def pg_available() -> bool:
    try:
        with psycopg.connect(f"{PG_SERVER}/postgres", connect_timeout=2):
            return True
    except psycopg.OperationalError:
        return False


def require_pg() -> None:
    """Fail the test (never skip) when the PostgreSQL server is down."""
    if not pg_available():
        pytest.fail(f"PostgreSQL not reachable at {PG_SERVER}")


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


def make_settings(kind: str, data_dir: Path, database: str = API_PG_DATABASE,
                  options: dict[str, Any] | None = None) -> Settings:
    """Settings for an empty database of ``kind`` (sqlite or postgresql): SQLite under
    ``data_dir``, or PostgreSQL database ``database`` (recreated); ``options`` are the other
    settings (default: :data:`API_SETTINGS`)."""
    url = None
    if kind == "postgresql":
        require_pg()
        url = recreate_pg_database(database)
    return Settings(data_dir=data_dir, database_url=url,
                    **(API_SETTINGS if options is None else options))


def clear_tables(settings: Settings) -> None:
    """Delete every row, children first (faster than TRUNCATE on a few small tables)."""
    with write_session(settings) as session:
        for table in reversed(Base.metadata.sorted_tables):
            session.execute(table.delete())


# --------------------------------------------------------------------------------------------
# Counting rows
# --------------------------------------------------------------------------------------------


def row_counts(settings: Settings) -> dict[str, int]:
    """Rows per table: compared before and after a rejected request."""
    with write_session(settings) as session:
        return {t.name: int(session.execute(
            text(f"SELECT count(*) FROM {t.name}")).scalar_one())
            for t in Base.metadata.sorted_tables}


def count(settings: Settings, model: Any, **where: Any) -> int:
    with session_factory(settings)() as session:
        query = select(func.count()).select_from(model)
        for name, value in where.items():
            query = query.where(getattr(model, name) == value)
        return int(session.scalar(query) or 0)


def runs_of(settings: Settings, study_id: uuid.UUID) -> list[models.Run]:
    with session_factory(settings)() as session:
        return list(session.scalars(select(models.Run).where(models.Run.study_id == study_id)
                                    .order_by(models.Run.index)))


# --------------------------------------------------------------------------------------------
# Projects, tokens and designs
# --------------------------------------------------------------------------------------------


@dataclass
class Tenant:
    project_id: object
    token: str


def make_tenant(settings: Settings, name: str) -> Tenant:
    """Project ``name`` with one API token."""
    with write_session(settings) as session:
        project = create_project(session=session, name=name)
        _, token = create_token(session=session, project=project, label="tests")
        return Tenant(project.id, token)


def add_design(settings: Settings) -> tuple[uuid.UUID, uuid.UUID]:
    """A project with the reference design: (project id, design id)."""
    with write_session(settings) as session:
        project = models.Project(name=f"test-{uuid.uuid4().hex[:8]}")
        session.add(project)
        session.flush()
        design, _ = repository.get_or_create_design(session=session, project_id=project.id,
                                                    design=reference_design())
        return project.id, design.id


def ltca_dataset(settings: Settings) -> tuple[uuid.UUID, uuid.UUID, uuid.UUID]:
    """(project, design, dataset): the built-in LTCA of the reference design, uploaded."""
    from solver.ltca.builtin import generate_ltca
    from solver.ltca.format import dumps_csv, loads

    project_id, design_id = add_design(settings)
    csv_text = dumps_csv(generate_ltca(reference_design(), [300.0]))
    with write_session(settings) as session:
        row, _ = repository.get_or_create_ltca_dataset(
            session=session, design=session.get_one(models.Design, design_id),
            raw=csv_text.encode("utf-8"), data=loads(csv_text, reference_design()),
            file_format="csv",
            source_tool="hypodyn built-in", source_version="test", notes="")
        return project_id, design_id, row.id
