"""Error responses: every 4xx has a ``detail``; 422s list ``{loc, msg}`` problems.

``loc`` is a dotted path: the field path inside the body (``bodies.pinion.mass``, no ``body``
prefix), ``query.<name>`` / ``path.<name>`` / ``header.<name>`` for parameters, or a file
location (``row 12, column nx``) for LTCA uploads.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from fastapi import FastAPI, HTTPException, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import IntegrityError

from service.db.arrays import ArrayChecksumError


def not_found(resource: str) -> HTTPException:
    """404 ``"<resource> not found"``: also what another project's resources look like."""
    return HTTPException(status.HTTP_404_NOT_FOUND, detail=f"{resource} not found")


def problem(loc: str, msg: str) -> dict[str, str]:
    return {"loc": loc, "msg": msg}


def unprocessable(problems: Iterable[dict[str, str]]) -> HTTPException:
    """422 listing ``problems`` (each from :func:`problem`)."""
    return HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=list(problems))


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


def register_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(IntegrityError, _integrity_error)
    app.add_exception_handler(ArrayChecksumError, _checksum_error)
