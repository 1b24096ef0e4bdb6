"""Engine and session factory: one place each, built per process from Settings.

SQLite gets WAL, a busy timeout, foreign keys and ``synchronous=NORMAL`` on every connection,
and write transactions that read first use ``BEGIN IMMEDIATE`` (:func:`write_session`), so two
writers queue instead of failing. PostgreSQL engines use ``pool_pre_ping`` to survive restarts.
Engines must not cross ``fork()``: workers call :func:`reset_engines` in each child.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

from service.settings import Settings

_engines: dict[tuple[int, str], Engine] = {}

#: Seconds a SQLite writer waits for the lock before "database is locked".
SQLITE_BUSY_TIMEOUT_S = 30


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    dbapi_connection.isolation_level = None          # we issue BEGIN ourselves
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")        # readers never block the writer
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_S * 1000}")
    cursor.execute("PRAGMA foreign_keys=ON")         # SQLite ignores FKs unless told
    cursor.execute("PRAGMA synchronous=NORMAL")      # safe with WAL, much faster than FULL
    cursor.close()


def _begin(conn: Any) -> None:
    conn.exec_driver_sql(f"BEGIN {conn.get_execution_options().get('sqlite_begin', 'DEFERRED')}")


def engine_for(settings: Settings) -> Engine:
    """The engine of ``settings.database`` for this process (created on first use)."""
    key = (os.getpid(), settings.database)
    engine = _engines.get(key)
    if engine is None:
        url = settings.database
        if url.startswith("sqlite"):
            settings.data_dir.mkdir(parents=True, exist_ok=True)
            engine = create_engine(url, connect_args={"check_same_thread": False})
            event.listen(engine, "connect", _sqlite_pragmas)
            event.listen(engine, "begin", _begin)
        else:
            engine = create_engine(url, pool_pre_ping=True, pool_size=5, max_overflow=10)
        _engines[key] = engine
    return engine


def reset_engines() -> None:
    """Forget engines inherited over fork (without closing the parent's connections)."""
    for key in [k for k in _engines if k[0] != os.getpid()]:
        _engines.pop(key).dispose(close=False)


def session_factory(settings: Settings) -> sessionmaker[Session]:
    return sessionmaker(engine_for(settings), expire_on_commit=False)


@contextmanager
def write_session(settings: Settings) -> Iterator[Session]:
    """A session that commits on success and rolls back on error. On SQLite its transaction
    takes the write lock up front (BEGIN IMMEDIATE), so read-then-write transactions of two
    processes queue on the busy timeout instead of failing with "database is locked"."""
    engine = engine_for(settings)
    if engine.dialect.name == "sqlite":
        engine = engine.execution_options(sqlite_begin="IMMEDIATE")
    session = Session(engine, expire_on_commit=False)
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()
