"""Dependencies of the routes: settings, the session (the only way a route gets one), the
caller's project from its bearer token (checked by :mod:`service.api.authgate` before the
body is read), and pagination."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Query, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from service.api.authgate import SCOPE_KEY, authenticate_token
from service.auth import READ_ONLY_REFUSED, UNAUTHORIZED, Authenticated
from service.db.models import Project
from service.db.session import engine_for
from service.settings import Settings

#: Methods whose requests only read; every other method gets a write transaction.
READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def get_settings(request: Request) -> Settings:
    """The Settings the app was created with."""
    settings: Settings = request.app.state.settings
    return settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_session(request: Request, settings: SettingsDep) -> Iterator[Session]:
    """One session per request; routes that write commit it themselves, before responding.

    Writes take SQLite's write lock up front (``BEGIN IMMEDIATE``), so concurrent
    read-then-write requests queue on the busy timeout instead of failing. Anything not
    committed is rolled back when the session closes (errors included): no half-written rows.
    """
    engine = engine_for(settings)
    if request.method not in READ_METHODS and engine.dialect.name == "sqlite":
        engine = engine.execution_options(sqlite_begin="IMMEDIATE")
    session = Session(engine, expire_on_commit=False)
    try:
        yield session
    finally:
        session.close()


SessionDep = Annotated[Session, Depends(get_session, scope="function")]

_bearer = HTTPBearer(auto_error=False, description="a project token: `Authorization: Bearer "
                     "<token>` (create one with `hypodyn admin create-token PROJECT`)")


def current_project(
    request: Request,
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Project:
    """The project of the request's bearer token, as the auth gate found it; 401 without a
    valid token, 403 for a read-only token's write (checked here too when no gate ran)."""
    auth: Authenticated | None = request.scope.get(SCOPE_KEY)
    if auth is None and credentials is not None and credentials.credentials:
        auth = authenticate_token(settings, credentials.credentials)
    if auth is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, detail=UNAUTHORIZED,
                            headers={"WWW-Authenticate": "Bearer"})
    if not auth.may(request.method):
        raise HTTPException(status.HTTP_403_FORBIDDEN, detail=READ_ONLY_REFUSED)
    return auth.project


CurrentProject = Annotated[Project, Depends(current_project)]

Limit = Annotated[int, Query(ge=1, le=1000, description="page size, items")]
#: Largest id-like integer accepted in a query (fits the 32-bit INTEGER columns of PostgreSQL).
MAX_INT32 = 2**31 - 1
Offset = Annotated[int, Query(ge=0, le=MAX_INT32, description="items to skip")]
