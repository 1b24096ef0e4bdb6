"""Base models and constrained types shared by the API schemas."""

from __future__ import annotations

import math
import uuid
from datetime import UTC, datetime
from typing import Annotated, Any, Generic, TypeVar

from pydantic import (
    AfterValidator,
    AllowInfNan,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StringConstraints,
)

from solver.fields import NAME_MAX, NOTE_MAX, VERSION_MAX, WORD_MAX, checked

T = TypeVar("T")

# Query-parameter types (docs/input-validation.md; the rules live in solver.fields): text
# without control characters and within its column's length, finite floats. A violation is a
# 422 at ``query.<name>`` (``query.<name>.<i>`` for the i-th of a repeated parameter).
#: A one-line name in a query (source_tool, ...), at most NAME_MAX characters.
QueryName = Annotated[str, StringConstraints(max_length=NAME_MAX),
                       AfterValidator(checked(NAME_MAX))]
#: A version in a query, at most VERSION_MAX characters.
QueryVersion = Annotated[str, StringConstraints(max_length=VERSION_MAX),
                          AfterValidator(checked(VERSION_MAX))]
#: Free text in a query (notes: tab and line breaks allowed), at most NOTE_MAX characters.
QueryNote = Annotated[str, StringConstraints(max_length=NOTE_MAX),
                       AfterValidator(checked(NOTE_MAX, multiline=True))]
#: A word in a query (a sweep direction, ...), at most WORD_MAX characters.
QueryWord = Annotated[str, StringConstraints(max_length=WORD_MAX),
                       AfterValidator(checked(WORD_MAX))]
#: Longest result filter ``column op value`` in a query, characters.
FILTER_MAX = 200
#: One result filter in a query, at most FILTER_MAX characters.
QueryFilter = Annotated[str, StringConstraints(max_length=FILTER_MAX),
                         AfterValidator(checked(FILTER_MAX))]
#: A finite float in a query: ``inf``, ``-inf`` and ``nan`` are refused.
QueryNumber = Annotated[float, AllowInfNan(False)]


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
