"""Pre-encoded JSON answers of the hot read routes, with an ETag and ``If-None-Match`` → 304.

The body is encoded once (orjson for plain rows, pydantic's serializer for models) and
returned as a :class:`~starlette.responses.Response`, so FastAPI neither validates nor encodes
it again. The ETag is a digest of those bytes: a client that sends it back in
``If-None-Match`` gets ``304 Not Modified`` without a body while the answer is unchanged. It
is weak (``W/"…"``) because the compression middleware may change the bytes on the wire.
"""

from __future__ import annotations

import hashlib
from typing import Any

import orjson
from fastapi import Request, Response, status
from pydantic import BaseModel

#: Headers of every cached answer: a client (or a proxy, privately) keeps it, asks again.
CACHE_CONTROL = "private, no-cache"


def etag(body: bytes) -> str:
    """The weak ETag of ``body``: 128 bits of BLAKE2b."""
    return f'W/"{hashlib.blake2b(body, digest_size=16).hexdigest()}"'


def matches(if_none_match: str | None, tag: str) -> bool:
    """Whether an ``If-None-Match`` header names ``tag`` (weak comparison, ``*`` matches)."""
    if not if_none_match:
        return False
    bare = tag.removeprefix("W/")
    for candidate in if_none_match.split(","):
        candidate = candidate.strip()
        if candidate == "*" or candidate.removeprefix("W/") == bare:
            return True
    return False


def encoded(request: Request, body: bytes) -> Response:
    """``body`` (JSON) with its ETag, or 304 without a body if the client has it already."""
    tag = etag(body)
    headers = {"ETag": tag, "Cache-Control": CACHE_CONTROL}
    if matches(request.headers.get("if-none-match"), tag):
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
    return Response(body, media_type="application/json", headers=headers)


def json_rows(request: Request, payload: Any) -> Response:
    """``payload`` (dicts, lists, str, int, float, UUID, None) as JSON: orjson, where NaN and
    ±inf become null (JSON has no non-finite numbers)."""
    return encoded(request, orjson.dumps(payload))


def json_model(request: Request, model: BaseModel) -> Response:
    """``model`` as JSON through its own serializer (times, enums as the schema says)."""
    return encoded(request, model.__pydantic_serializer__.to_json(model))
