"""Error responses: every 4xx has a ``detail``; 422s list ``{loc, msg}`` problems.

``loc`` is a dotted path: the field path inside the body (``bodies.pinion.mass``, no ``body``
prefix), ``query.<name>`` / ``path.<name>`` / ``header.<name>`` for parameters, a file
location (``row 12, column nx``) for LTCA uploads, or ``body`` for a body that cannot be parsed
(FastAPI's bare 400 "There was an error parsing the body" becomes that 422, with the reason).
A database outage is a 503 ``{"detail": DATABASE_UNAVAILABLE}`` with ``Retry-After``
(:data:`RETRY_AFTER_S` seconds). docs/input-validation.md lists them all.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from fastapi import FastAPI, HTTPException, Request, status
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy.exc import DBAPIError, DisconnectionError, IntegrityError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from sqlalchemy.orm import Session
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.db.arrays import ArrayChecksumError
from service.retention import InUse

log = logging.getLogger(__name__)

#: The 503 body while the database cannot be reached, and the Retry-After it sends, seconds.
DATABASE_UNAVAILABLE = "database unavailable, retry later"
RETRY_AFTER_S = 5


def not_found(resource: str) -> HTTPException:
    """404 ``"<resource> not found"``: also what another project's resources look like."""
    return HTTPException(status.HTTP_404_NOT_FOUND, detail=f"{resource} not found")


def problem(loc: str, msg: str) -> dict[str, str]:
    return {"loc": loc, "msg": msg}


def unprocessable(problems: Iterable[dict[str, str]]) -> HTTPException:
    """422 listing ``problems`` (each from :func:`problem`)."""
    return HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=list(problems))


def deleted(session: Session, remove: Callable[[], object]) -> Response:
    """Run ``remove`` (a :mod:`service.retention` deletion) and commit: 204, or 409 naming
    the work that still uses the resource (nothing deleted)."""
    try:
        remove()
    except InUse as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


def too_large(limit: int) -> HTTPException:
    """413 naming the limit."""
    return HTTPException(status.HTTP_413_CONTENT_TOO_LARGE,
                         detail=f"upload too large: the limit is {limit} bytes")


def location(loc: Sequence[int | str], error_type: str = "") -> str:
    """A pydantic error location as a dotted path, without the ``body`` prefix and without
    the union-member tags pydantic inserts (``tuple[float, float, float]``)."""
    parts = [str(p) for p in loc if not str(p).startswith(("tuple[", "function-"))]
    if parts[:1] == ["body"] and error_type != "json_invalid":
        parts = parts[1:]
    return ".".join(parts) or "(root)"


async def _validation_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors: list[dict[str, Any]] = list(exc.errors())
    detail = [problem(location(e["loc"], e.get("type", "")), e["msg"]) for e in errors]
    return JSONResponse({"detail": detail}, status.HTTP_422_UNPROCESSABLE_CONTENT)


async def _integrity_error(_request: Request, exc: Exception) -> JSONResponse:
    constraint = getattr(getattr(exc, "orig", None), "diag", None)
    name = getattr(constraint, "constraint_name", None)
    what = f" ({name})" if name else ""
    return JSONResponse({"detail": f"conflicts with an existing resource{what}"},
                        status.HTTP_409_CONFLICT)


async def _checksum_error(_request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status.HTTP_500_INTERNAL_SERVER_ERROR)


def _unparsable(cause: BaseException | None) -> str:
    """What made a request body unreadable, for the client."""
    if isinstance(cause, UnicodeDecodeError):
        return (f"the body is not valid UTF-8: byte {cause.start} "
                f"(0x{cause.object[cause.start]:02x}) is invalid")
    if isinstance(cause, RecursionError):
        return "the JSON body nests arrays and objects too deeply to parse"
    if cause is None:
        return "the body could not be parsed"
    return f"the body could not be parsed: {type(cause).__name__}: {cause}"


async def _http_error(request: Request, exc: Exception) -> Response:
    """Every HTTPException as JSON ``{"detail": ...}``; a 400 (FastAPI's "There was an error
    parsing the body", Starlette's malformed multipart) becomes a 422 naming the problem."""
    assert isinstance(exc, StarletteHTTPException)
    if exc.status_code != status.HTTP_400_BAD_REQUEST:
        return await http_exception_handler(request, exc)
    if exc.detail == "There was an error parsing the body":
        msg = _unparsable(exc.__cause__)
    else:
        msg = f"the body could not be parsed: {exc.detail}"
    return JSONResponse({"detail": [problem("body", msg)]},
                        status.HTTP_422_UNPROCESSABLE_CONTENT)


def database_unavailable(exc: BaseException) -> bool:
    """Whether ``exc`` means the database cannot be reached now (connection refused or lost,
    server shutting down, pool exhausted, SQLite busy), rather than a bad statement."""
    if isinstance(exc, OperationalError | DisconnectionError | PoolTimeoutError):
        return True
    return isinstance(exc, DBAPIError) and exc.connection_invalidated


def unavailable_response(exc: BaseException) -> JSONResponse:
    """The 503 ``{"detail": DATABASE_UNAVAILABLE}`` with ``Retry-After: RETRY_AFTER_S``."""
    log.warning("database unavailable: %s: %s", type(exc).__name__, str(exc).split("\n")[0])
    return JSONResponse({"detail": DATABASE_UNAVAILABLE}, status.HTTP_503_SERVICE_UNAVAILABLE,
                        headers={"Retry-After": str(RETRY_AFTER_S)})


async def _database_error(_request: Request, exc: Exception) -> JSONResponse:
    """503 with Retry-After while the database is unreachable; anything else stays a 500."""
    if not database_unavailable(exc):
        raise exc
    return unavailable_response(exc)


def register_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(IntegrityError, _integrity_error)
    app.add_exception_handler(ArrayChecksumError, _checksum_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    for error in (DBAPIError, DisconnectionError, PoolTimeoutError):
        app.add_exception_handler(error, _database_error)
