"""Designs: the request body is :class:`solver.design.Design` itself (SI units)."""

from __future__ import annotations

import uuid
from typing import Any

from pydantic import Field

from service.schemas.common import Resource


class DesignSummary(Resource):
    """A design in a list: everything but its body (``GET /designs/{id}`` has that)."""

    project_id: uuid.UUID = Field(description="owning project")
    name: str = Field(description="the design's name")
    content_hash: str = Field(
        description="SHA-256 (hex) of the canonical design JSON: sorted keys, floats as repr; "
        "equal designs have equal hashes")


class DesignRead(DesignSummary):
    """A stored design, in its canonical (validated, defaults filled in) form."""

    body: dict[str, Any] = Field(description="the design (solver.design.Design), SI units")
