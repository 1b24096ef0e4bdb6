"""ASGI middleware: a request-body size limit enforced while the body streams in (not after
it is read), and the 503 of a database outage for what runs outside the routes."""

from __future__ import annotations

from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.errors import database_unavailable, too_large, unavailable_response

#: Bytes allowed above the upload limit for multipart framing (boundaries, part headers):
#: the route checks the file itself against the exact limit.
MULTIPART_ALLOWANCE = 64 * 2**10


class BodyLimitMiddleware:
    """Reject request bodies over ``limit`` + :data:`MULTIPART_ALLOWANCE` bytes with 413.

    A declared ``Content-Length`` over the cap is refused before any byte is read; a chunked
    body is counted as it arrives and cut off (413 raised into the reading route) once the
    count passes the cap, so memory stays bounded whatever the client sends.
    """

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit
        self.cap = limit + MULTIPART_ALLOWANCE

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.cap:
            detail = too_large(self.limit).detail
            await JSONResponse({"detail": detail}, status_code=413)(scope, receive, send)
            return
        received = 0

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.cap:
                    raise too_large(self.limit)
            return message

        await self.app(scope, limited_receive, send)


class DatabaseOutageMiddleware:
    """503 ``database unavailable, retry later`` with ``Retry-After`` for a database outage in
    any middleware inside it (the authentication gate looks the token up before a route runs,
    outside the app's exception handlers); other errors, and errors after the response has
    started, pass through unchanged."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception as exc:
            if started or not database_unavailable(exc):
                raise
            await unavailable_response(exc)(scope, receive, send)
