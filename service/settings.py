"""Service configuration: one pydantic-settings class, environment prefix ``HYPODYN_``.

With nothing set, hypodyn runs embedded: SQLite under ``data_dir`` and an in-process worker
pool. Setting ``HYPODYN_BROKER_URL`` (Redis) switches run execution to Celery workers; setting
``HYPODYN_DATABASE_URL`` points every process at the same database (PostgreSQL in production).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="HYPODYN_", extra="ignore")

    data_dir: Path = Field(default=Path("hypodyn-data"), description="embedded database and files")
    database_url: SecretStr | None = Field(
        default=None, description="SQLAlchemy URL; default sqlite:///<data_dir>/hypodyn.db")
    broker_url: str | None = Field(
        default=None, description="Celery broker (redis://…); unset: embedded worker pool")
    max_upload_bytes: int = Field(default=50 * 2**20, gt=0, description="LTCA upload limit")
    sweep_chunk_points: int = Field(default=10, gt=0, description="points per sweep task")
    max_attempts: int = Field(default=3, gt=0, description="worker-loss requeues per run")
    heartbeat_timeout_s: float = Field(
        default=10.0, gt=0, description="a leased job silent this long lost its worker, s")
    reaper_interval_s: float = Field(default=2.0, gt=0, description="between reaper passes, s")
    lost_message_grace_s: float = Field(
        default=5.0, gt=0, description="a dispatched message the broker no longer holds after "
                                       "this long was lost and is sent again, s")
    outbox_retention_s: float = Field(
        default=3600.0, gt=0, description="dispatched outbox rows are deleted after this, s")
    embedded_workers: int = Field(default=2, gt=0, description="threads of the embedded pool")
    visibility_timeout_s: int = Field(default=3600, gt=0, description="Redis redelivery")
    chunk_time_limit_s: float = Field(
        default=3000.0, gt=0, description="soft time limit of one task (a chunk fails past "
                                          "it; the hard limit is 60 s later)")
    nltv_workers: int = Field(default=1, gt=0, description="threads per sweep task")
    browser_session_hours: float = Field(
        default=12.0, gt=0, description="a web-browser sign-in (/ui/) lasts this long, h")
    secure_cookies: bool = Field(
        default=True, description="the /ui/ session cookie is Secure (sent over HTTPS and to "
                                  "localhost only); false for plain HTTP on another host")
    metrics_token: SecretStr | None = Field(
        default=None, description="bearer token GET /metrics requires; unset: open like /health")

    @field_validator("database_url")
    @classmethod
    def _known_driver(cls, v: SecretStr | None) -> SecretStr | None:
        if v is None:
            return v
        url = v.get_secret_value()
        if url.startswith("postgresql://"):
            url = "postgresql+psycopg://" + url.removeprefix("postgresql://")
        if not url.startswith(("sqlite", "postgresql+psycopg://")):
            raise ValueError("database_url must be sqlite:///… or postgresql://…")
        if url.startswith("postgresql") and importlib.util.find_spec("psycopg") is None:
            raise ValueError("a PostgreSQL database needs its driver, psycopg: "
                             "python -m pip install 'hypodyn[postgresql]'")
        return SecretStr(url)

    @property
    def database(self) -> str:
        """The SQLAlchemy URL in force."""
        if self.database_url is not None:
            return self.database_url.get_secret_value()
        return f"sqlite:///{(self.data_dir / 'hypodyn.db').resolve()}"

    @property
    def mode(self) -> Literal["embedded", "distributed"]:
        return "distributed" if self.broker_url else "embedded"
