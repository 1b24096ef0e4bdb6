"""Studies and runs. The study specification itself is :class:`service.study_spec.StudySpec`."""

from __future__ import annotations

import uuid
from typing import Any

from pydantic import Field

from service.lifecycle import StudyState
from service.schemas.common import InputModel, OutputModel, Resource, UtcDatetime
from service.study_spec import StudySpec


class StudyCreate(InputModel):
    """A study to submit: a stored design and what to compute over which parameter space."""

    design_id: uuid.UUID = Field(description="a design of the caller's project")
    spec: StudySpec


class StudyProgress(OutputModel):
    """Runs per state, and operating points computed over all runs."""

    queued: int = 0
    running: int = 0
    succeeded: int = 0
    failed: int = 0
    failed_resource: int = Field(default=0, description="failed after repeated worker loss")
    cancelled: int = 0
    points_done: int = Field(default=0, description="operating points computed")
    points_total: int = Field(default=0, description="operating points in all runs")
    chunks_done: int = Field(default=0, description="sweep chunks computed")
    chunks_total: int = Field(default=0, description="sweep chunks in all runs")


class StudyCreated(OutputModel):
    """The submitted study."""

    id: uuid.UUID
    n_runs: int = Field(description="runs the parameter space expanded into")
    state: StudyState
    parent_id: uuid.UUID | None = Field(
        default=None, description="the study this one was derived from, if any")


class StudyRead(Resource):
    design_id: uuid.UUID
    name: str
    state: StudyState
    cancel_requested: bool
    n_runs: int
    idempotency_key: str | None
    finished: UtcDatetime | None = Field(description="when the last run ended, UTC")
    spec: dict[str, Any] = Field(description="the validated study specification")
    parent_id: uuid.UUID | None = Field(
        default=None, description="the study this one was derived from, if any")
    progress: StudyProgress


class StudySummary(Resource):
    """A study in a list (without its specification)."""

    design_id: uuid.UUID
    name: str
    state: StudyState
    n_runs: int
    finished: UtcDatetime | None


class StudyDerive(InputModel):
    """A study derived from another: the parent's specification changed by a JSON patch."""

    patch: list[dict[str, Any]] = Field(
        description="RFC 6902 operations on the parent's spec (paths like /space/parameters/"
                    "backlash, /analysis/sweep/n); runs left unchanged reuse the parent's")
    name: str | None = Field(default=None, max_length=200,
                             description="the new study's name (default: the parent's)")


class ResubmitResult(OutputModel):
    resubmitted: int = Field(description="failed runs queued again")
