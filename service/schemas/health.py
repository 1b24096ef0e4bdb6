"""The open /health endpoint."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from service.schemas.common import OutputModel


class DatabaseHealth(OutputModel):
    reachable: bool = Field(description="a trivial query succeeded")
    dialect: str = Field(description="sqlite or postgresql")
    error: str | None = Field(default=None, description="why it is unreachable")


class Health(OutputModel):
    status: Literal["ok", "degraded"] = Field(description="ok when the database is reachable")
    version: str = Field(description="hypodyn version")
    mode: Literal["embedded", "distributed"] = Field(
        description="embedded: in-process worker pool; distributed: Celery workers via broker")
    database: DatabaseHealth
