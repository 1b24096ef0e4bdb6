"""Browser sessions of the web study browser: sign in with a project token, a cookie, CSRF.

A browser signs in by pasting a project token (``/ui/login``). The server checks it exactly as
the API does (:func:`service.auth.authenticate`), stores a :class:`BrowserSession` row and sets
a cookie holding a random secret (HttpOnly, SameSite=Strict, Secure unless
``secure_cookies`` is off, path ``/ui``); the row keeps only the secret's SHA-256. Each request
looks the session up together with its token, so revoking or expiring the token ends its
sessions at once, and the session itself ends after ``browser_session_hours``.

Every form that changes something carries the session's CSRF token (a hidden field), checked
in constant time. The login form, before any session exists, uses a double-submit token: a
random value in a short-lived cookie and in the form, which must agree.
"""

from __future__ import annotations

import hmac
import secrets
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from service.auth import READ_ONLY, READ_WRITE, Authenticated, hash_token, utc
from service.db.models import BrowserSession, Project, Token

#: The session cookie (its value is the secret; path /ui).
COOKIE = "hypodyn_session"
#: The login form's double-submit cookie.
LOGIN_CSRF_COOKIE = "hypodyn_login_csrf"
#: The path both cookies are scoped to.
COOKIE_PATH = "/ui"
#: How long the login form's double-submit token lives, s.
LOGIN_CSRF_MAX_AGE_S = 3600
SECRET_BYTES = 32


@dataclass(frozen=True)
class SignedIn:
    """A request's browser session: who it is (as the API sees a bearer token) and its CSRF
    token."""

    session_id: uuid.UUID
    auth: Authenticated
    csrf_token: str

    @property
    def project(self) -> Project:
        return self.auth.project

    @property
    def may_write(self) -> bool:
        """Whether the token may change things (cancel, resubmit): not a read-only token."""
        return self.auth.may("POST")


def new_secret() -> str:
    """A random URL-safe secret (cookie values, CSRF tokens)."""
    return secrets.token_urlsafe(SECRET_BYTES)


def open_session(*, session: Session, auth: Authenticated, hours: float,
                 now: datetime | None = None) -> tuple[str, BrowserSession]:
    """A new browser session for an authenticated token; returns the cookie secret (shown
    once, never stored) and the row (added, not committed)."""
    now = now or datetime.now(UTC)
    secret = new_secret()
    row = BrowserSession(token_id=auth.token_id, secret_hash=hash_token(secret),
                         csrf_token=new_secret(), expires_at=now + timedelta(hours=hours))
    session.add(row)
    return secret, row


def find_session(*, session: Session, secret: str, now: datetime | None = None
                 ) -> SignedIn | None:
    """The live browser session of a cookie secret, or None (unknown, expired, or its token
    revoked or expired)."""
    if not secret:
        return None
    now = now or datetime.now(UTC)
    row = session.execute(
        select(BrowserSession.id, BrowserSession.csrf_token, BrowserSession.expires_at,
               Token.id, Token.scope, Token.expires_at, Project)
        .join(Token, BrowserSession.token_id == Token.id)
        .join(Project, Token.project_id == Project.id)
        .where(BrowserSession.secret_hash == hash_token(secret), Token.revoked.is_(False))
    ).one_or_none()
    if row is None:
        return None
    session_id, csrf_token, expires_at, token_id, scope, token_expires, project = row
    if utc(expires_at) <= now:  # type: ignore[operator]
        return None
    token_expires = utc(token_expires)
    if token_expires is not None and token_expires <= now:
        return None
    auth = Authenticated(token_id=token_id, scope=READ_ONLY if scope == READ_ONLY else READ_WRITE,
                         project=project)
    return SignedIn(session_id=session_id, auth=auth, csrf_token=csrf_token)


def close_session(*, session: Session, secret: str) -> None:
    """Delete the browser session of a cookie secret (sign out); nothing if there is none."""
    session.execute(delete(BrowserSession).where(
        BrowserSession.secret_hash == hash_token(secret)))


def prune_sessions(*, session: Session, now: datetime | None = None) -> int:
    """Delete expired browser sessions; returns how many."""
    now = now or datetime.now(UTC)
    result = session.execute(delete(BrowserSession).where(BrowserSession.expires_at <= now))
    return int(result.rowcount or 0)  # type: ignore[attr-defined]


def same_token(expected: str, given: str | None) -> bool:
    """Constant-time comparison of a CSRF token with the one a form sent."""
    return bool(given) and hmac.compare_digest(expected.encode(), (given or "").encode())


__all__ = ["COOKIE", "COOKIE_PATH", "LOGIN_CSRF_COOKIE", "LOGIN_CSRF_MAX_AGE_S", "SignedIn",
           "close_session", "find_session", "new_secret", "open_session", "prune_sessions",
           "same_token"]
