"""Base models and constrained types shared by the API schemas."""

from __future__ import annotations

import math
import uuid
from datetime import UTC, datetime
from typing import Annotated, Any, Generic, TypeVar

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field

T = TypeVar("T")


def _finite_or_none(value: Any) -> Any:
    """NaN and ±inf → None: JSON has no non-finite numbers, and null reads as "undefined"."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


#: A float that serialises as null where the stored value is NaN or infinite.
MaybeFloat = Annotated[float | None, BeforeValidator(_finite_or_none)]


def _utc(value: datetime) -> datetime:
    """Naive times are UTC (SQLite drops the zone of timezone-aware columns)."""
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


#: A timestamp, always timezone-aware (UTC), on SQLite as on PostgreSQL.
UtcDatetime = Annotated[datetime, AfterValidator(_utc)]


class InputModel(BaseModel):
    """A request body: unknown fields are rejected (422 naming the field)."""

    model_config = ConfigDict(extra="forbid")


class OutputModel(BaseModel):
    """A response body, built from ORM objects or dicts; unknown attributes are ignored."""

    model_config = ConfigDict(extra="ignore", from_attributes=True)


class Resource(OutputModel):
    """A stored resource: identified by a UUID, with its creation time."""

    id: uuid.UUID = Field(description="resource id")
    created: UtcDatetime = Field(description="creation time, UTC")


class Page(OutputModel, Generic[T]):
    """One page of a list: ``data`` and the total ``count`` of matching items."""

    data: list[T] = Field(description="the items of this page")
    count: int = Field(description="number of matching items over all pages")


class Problem(OutputModel):
    """One reason a request was rejected."""

    loc: str = Field(description="where: a field path (bodies.pinion.mass), a file location "
                                 "(row 12, column nx) or a parameter (query.filter)")
    msg: str = Field(description="what is wrong, with the offending value")


class ValidationProblem(OutputModel):
    """422: every problem found in the request."""

    detail: list[Problem]


class Message(OutputModel):
    """An error with a one-line reason (401, 404, 409, 413, 415)."""

    detail: str = Field(description="what went wrong, e.g. 'design not found'")
