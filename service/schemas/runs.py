"""Runs: the points of a study's parameter space (independent of the study specification)."""

from __future__ import annotations

import uuid
from typing import Any

from pydantic import Field

from service.lifecycle import RunState
from service.schemas.common import Resource, UtcDatetime


class RunRead(Resource):
    """One point of a study's parameter space."""

    study_id: uuid.UUID
    index: int = Field(description="index of the run in its study")
    parameters: dict[str, Any] = Field(description="field path → value of this run, SI units")
    state: RunState
    attempts: int = Field(description="executions started (worker-loss redeliveries count)")
    chunks_total: int
    chunks_done: int
    points_total: int = Field(description="operating points in this run")
    points_done: int
    heartbeat_at: UtcDatetime | None
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None
    worker: str
    error: str = Field(description="why the run failed ('' otherwise)")
    summary: dict[str, Any] | None = Field(description="run-level results (modes, LTI peaks)")
    content_key: str | None = Field(
        default=None, description="SHA-256 of the run's inputs (design variant, mesh source, "
                                  "analysis, solver version); equal keys give equal results")
    reused_from: uuid.UUID | None = Field(
        default=None, description="the run whose stored results this run copied (or, while "
                                  "queued, waits for); null when computed")
