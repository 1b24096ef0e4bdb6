"""Alembic migrations of the hypodyn database, configured from :class:`~service.settings.Settings`.

There is no ``alembic.ini``: :func:`alembic_config` builds the configuration in code, so the
same ``Settings`` (environment ``HYPODYN_*``) drive the server, the workers, the tests and
migrations alike. ``hypodyn serve``, the workers and the test fixtures call
:func:`upgrade_database` at startup; it is idempotent and safe to run from several processes
at once (PostgreSQL: an advisory lock; SQLite: ``BEGIN IMMEDIATE``).

A new revision, after changing ``service/db/models.py``::

    python -c "from alembic import command; from service.db.migrations import alembic_config; \\
    command.revision(alembic_config(), autogenerate=True, message='what changed')"
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config

from service.settings import Settings

#: Folder holding ``env.py`` and ``versions/``.
MIGRATIONS_DIR = Path(__file__).resolve().parent


def alembic_config(settings: Settings | None = None) -> Config:
    """An Alembic configuration for ``settings`` (default: from the environment)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["settings"] = settings if settings is not None else Settings()
    return cfg


def upgrade_database(settings: Settings, revision: str = "head") -> None:
    """Bring the database of ``settings`` to ``revision`` (creating it from empty if need be)."""
    command.upgrade(alembic_config(settings), revision)
