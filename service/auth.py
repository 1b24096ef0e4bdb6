"""Projects and their bearer tokens.

A token is ``secrets.token_urlsafe(32)`` (256 random bits), shown once when created and stored
only as its SHA-256 hex digest, so a leaked database does not leak usable tokens. A request's
token is hashed and looked up by digest (an equality on a unique index) on every request:
revocation and expiry take effect on the next one (nothing is cached).

A token has a *scope*: ``read-write``, or ``read-only`` (GET and HEAD only: a pipeline that
reads results cannot submit work). It may expire (``expires_at``, UTC). Its ``last_used_at``
is refreshed at most once per :data:`LAST_USED_RESOLUTION` so that reads cost no write each.
"""

from __future__ import annotations

import hashlib
import logging
import secrets
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Literal

from sqlalchemy import or_, select, update
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from service.db.models import Project, Token

log = logging.getLogger(__name__)

#: Random bytes per token (token_urlsafe encodes them as 43 characters).
TOKEN_BYTES = 32
#: The scopes of a token.
TokenScope = Literal["read-write", "read-only"]
READ_WRITE: TokenScope = "read-write"
READ_ONLY: TokenScope = "read-only"
#: Methods a read-only token may use.
READ_ONLY_METHODS = frozenset({"GET", "HEAD"})
#: ``last_used_at`` is written at most this often per token.
LAST_USED_RESOLUTION = timedelta(minutes=1)

UNAUTHORIZED = "missing or invalid bearer token"
READ_ONLY_REFUSED = ("this token is read-only: it may only GET and HEAD (create a read-write "
                     "token with hypodyn admin create-token)")


def generate_token() -> str:
    """A new random bearer token."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def hash_token(token: str) -> str:
    """SHA-256 hex digest of ``token``: what the database stores."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def utc(t: datetime | None) -> datetime | None:
    """``t`` as an aware UTC time (SQLite returns naive ones)."""
    return t.replace(tzinfo=UTC) if t is not None and t.tzinfo is None else t


def create_project(*, session: Session, name: str) -> Project:
    """Add a project; flushes (IntegrityError if the name is taken)."""
    project = Project(name=name)
    session.add(project)
    session.flush()
    return project


def get_project_by_name(*, session: Session, name: str) -> Project | None:
    return session.scalars(select(Project).where(Project.name == name)).one_or_none()


def create_token(*, session: Session, project: Project, label: str = "",
                 scope: TokenScope = READ_WRITE, expires_at: datetime | None = None
                 ) -> tuple[Token, str]:
    """Add a token of ``project``; returns the row and the clear token (shown once).

    ``expires_at`` (aware; None: never) must lie in the future.
    """
    if expires_at is not None and (expires_at.tzinfo is None
                                   or expires_at <= datetime.now(UTC)):
        raise ValueError("expires_at must be an aware time in the future")
    clear = generate_token()
    token = Token(project_id=project.id, token_hash=hash_token(clear), label=label,
                  scope=scope, expires_at=expires_at)
    session.add(token)
    session.flush()
    return token, clear


@dataclass(frozen=True)
class Authenticated:
    """Who a request is: its token's id and scope, and the token's project (loaded)."""

    token_id: uuid.UUID
    scope: TokenScope
    project: Project

    def may(self, method: str) -> bool:
        """Whether the token's scope allows ``method``."""
        return self.scope == READ_WRITE or method.upper() in READ_ONLY_METHODS


def authenticate(*, session: Session, token: str, now: datetime | None = None
                 ) -> Authenticated | None:
    """The token's identity if it is valid (known, not revoked, not expired), else None.

    Refreshes ``last_used_at`` when it is older than :data:`LAST_USED_RESOLUTION`, in its own
    transaction on ``session`` (a failed write is logged, never fatal): call it with a session
    of its own, not a request's (it ends the session's transaction).
    """
    now = now or datetime.now(UTC)
    row = session.execute(
        select(Token.id, Token.scope, Token.expires_at, Token.last_used_at, Project)
        .join(Project, Token.project_id == Project.id)
        .where(Token.token_hash == hash_token(token), Token.revoked.is_(False))).one_or_none()
    if row is None:
        return None
    token_id, scope, expires_at, last_used, project = row
    session.expunge(project)  # the caller reads it after this session has ended
    session.rollback()  # end the read: on SQLite a write inside a stale read fails at once
    expires_at = utc(expires_at)
    if expires_at is not None and expires_at <= now:
        return None
    last_used = utc(last_used)
    if last_used is None or now - last_used >= LAST_USED_RESOLUTION:
        _touch(session, token_id, now)
    return Authenticated(token_id=token_id, scope=READ_ONLY if scope == READ_ONLY else READ_WRITE,
                         project=project)


def _touch(session: Session, token_id: uuid.UUID, now: datetime) -> None:
    """Set ``last_used_at`` unless a concurrent request did within the resolution."""
    try:
        session.execute(update(Token).where(
            Token.id == token_id,
            or_(Token.last_used_at.is_(None),
                Token.last_used_at < now - LAST_USED_RESOLUTION)).values(last_used_at=now))
        session.commit()
    except OperationalError as exc:  # a busy or unreachable database must not refuse a read
        session.rollback()
        log.warning("could not record the last use of token %s: %s", token_id, exc)


def list_tokens(*, session: Session, project: Project | None = None) -> Sequence[Token]:
    """Tokens (all, or of ``project``), oldest first, with their projects loaded."""
    query = select(Token).join(Project, Token.project_id == Project.id)
    if project is not None:
        query = query.where(Token.project_id == project.id)
    return session.scalars(query.order_by(Project.name, Token.created, Token.id)).all()


def revoke_token(*, session: Session, token_id: uuid.UUID) -> Token | None:
    """Revoke a token by id (effective on the next request); None if there is none."""
    row = session.get(Token, token_id)
    if row is not None:
        row.revoked = True
        session.flush()
    return row


def token_state(token: Token, now: datetime | None = None) -> str:
    """``active``, ``revoked`` or ``expired``."""
    now = now or datetime.now(UTC)
    expires_at = utc(token.expires_at)
    if token.revoked:
        return "revoked"
    if expires_at is not None and expires_at <= now:
        return "expired"
    return "active"
