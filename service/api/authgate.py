"""Authentication before the body: a pure ASGI middleware in front of ``/api/v1``.

Every request under the API prefix needs ``Authorization: Bearer <token>``. The gate hashes
the token and looks it up (:func:`service.auth.authenticate`, in a worker thread with a
session of its own) *before* the application reads a byte of the body, so an anonymous or
bad-token client gets its 401, and a read-only token its 403 for a POST, however large the
body it announced. A request that passes carries its :class:`~service.auth.Authenticated` in
the ASGI scope (:data:`SCOPE_KEY`), where :func:`service.api.deps.current_project` takes the
route's project from. Nothing is cached: a revoked or expired token fails its next request.
"""

from __future__ import annotations

from anyio import to_thread
from sqlalchemy.orm import Session
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from service.auth import READ_ONLY_REFUSED, UNAUTHORIZED, Authenticated, authenticate
from service.db.session import engine_for
from service.settings import Settings

#: The ASGI scope entry holding the request's :class:`~service.auth.Authenticated`.
SCOPE_KEY = "hypodyn.auth"
CHALLENGE = {"WWW-Authenticate": "Bearer"}
#: Headers of a refusal whose body was announced and is never read: the connection closes,
#: so the server does not go on receiving (and discarding) the rest.
CLOSE = {"Connection": "close"}


def bearer_token(scope: Scope) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header, or None."""
    for name, value in scope.get("headers", ()):
        if name == b"authorization":
            scheme, _, token = value.decode("latin-1").partition(" ")
            token = token.strip()
            return token if scheme.lower() == "bearer" and token else None
    return None


def announces_body(scope: Scope) -> bool:
    """Whether the request declares a body (a non-zero Content-Length, or chunked)."""
    for name, value in scope.get("headers", ()):
        if name == b"content-length" and value.strip() not in (b"", b"0"):
            return True
        if name == b"transfer-encoding":
            return True
    return False


def authenticate_token(settings: Settings, token: str) -> Authenticated | None:
    """:func:`service.auth.authenticate` in a short session of its own (blocking)."""
    with Session(engine_for(settings), expire_on_commit=False) as session:
        return authenticate(session=session, token=token)


class AuthGate:
    """401 for a request under ``prefix`` without a valid token, 403 for a read-only token's
    write, both before the body is read; otherwise the request goes on with its identity in
    ``scope[SCOPE_KEY]``."""

    def __init__(self, app: ASGIApp, settings: Settings, prefix: str) -> None:
        self.app = app
        self.settings = settings
        self.prefix = prefix.rstrip("/")

    def _guarded(self, path: str) -> bool:
        return path == self.prefix or path.startswith(self.prefix + "/")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not self._guarded(scope.get("path", "")):
            await self.app(scope, receive, send)
            return
        token = bearer_token(scope)
        auth = None
        if token is not None:
            auth = await to_thread.run_sync(authenticate_token, self.settings, token)
        if auth is not None and auth.may(scope["method"]):
            scope[SCOPE_KEY] = auth
            await self.app(scope, receive, send)
            return
        close = CLOSE if announces_body(scope) else {}
        if auth is None:
            reply = JSONResponse({"detail": UNAUTHORIZED}, status_code=401,
                                 headers={**CHALLENGE, **close})
        else:
            reply = JSONResponse({"detail": READ_ONLY_REFUSED}, status_code=403, headers=close)
        await reply(scope, receive, send)
