"""Alembic environment: the database and metadata come from Settings and the ORM models.

SQLite runs in batch mode (``render_as_batch``), since it cannot ALTER most constraints in
place. A batch operation rebuilds a table (copy, ``DROP TABLE``, rename); with foreign keys
enforced, that ``DROP TABLE`` would delete the rows of every table that references it through
``ON DELETE CASCADE``, so on SQLite foreign keys are off while migrating, checked with
``PRAGMA foreign_key_check`` before the commit, and on again afterwards. Concurrent upgrades (a
server and workers starting together) serialise: on PostgreSQL through a transaction-scoped
advisory lock, on SQLite through ``BEGIN IMMEDIATE``.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import text

from service.db.models import Base
from service.db.session import engine_for
from service.settings import Settings

#: Key of the PostgreSQL advisory lock held while migrating (any constant; "hypodyn" in ASCII).
ADVISORY_LOCK_KEY = 0x6879706F64796E

target_metadata = Base.metadata


def _settings() -> Settings:
    settings = context.config.attributes.get("settings")
    return settings if isinstance(settings, Settings) else Settings()


def run_migrations_offline() -> None:
    """Emit SQL to stdout instead of running it (``alembic upgrade --sql``)."""
    url = _settings().database
    context.configure(url=url, target_metadata=target_metadata, literal_binds=True,
                      render_as_batch=url.startswith("sqlite"), compare_type=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    engine = engine_for(_settings())
    sqlite = engine.dialect.name == "sqlite"
    if sqlite:
        engine = engine.execution_options(sqlite_begin="IMMEDIATE")
    with engine.connect() as connection:
        if sqlite:  # outside any transaction, where the pragma takes effect
            connection.connection.driver_connection.execute(  # type: ignore[union-attr]
                "PRAGMA foreign_keys=OFF")
        try:
            context.configure(connection=connection, target_metadata=target_metadata,
                              render_as_batch=sqlite, compare_type=True)
            with context.begin_transaction():
                if sqlite:
                    broken = connection.execute(text("PRAGMA foreign_key_check")).all()
                    if broken:
                        raise RuntimeError(f"foreign keys broken before migrating: {broken[:5]}")
                else:
                    connection.execute(text("SELECT pg_advisory_xact_lock(:k)"),
                                       {"k": ADVISORY_LOCK_KEY})
                context.run_migrations()
                if sqlite:
                    broken = connection.execute(text("PRAGMA foreign_key_check")).all()
                    if broken:
                        raise RuntimeError(f"a migration broke foreign keys: {broken[:5]}")
        finally:
            if sqlite:
                connection.connection.driver_connection.execute(  # type: ignore[union-attr]
                    "PRAGMA foreign_keys=ON")
                # the pragma is a no-op inside a transaction, which SQLAlchemy may still hold
                # here: never hand this connection back to the pool with foreign keys off
                # (ON DELETE SET NULL / CASCADE would silently not apply on it)
                connection.invalidate()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
