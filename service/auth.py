"""Projects and their bearer tokens.

A token is ``secrets.token_urlsafe(32)`` (256 random bits), shown once when created and stored
only as its SHA-256 hex digest, so a leaked database does not leak usable tokens. A request's
token is hashed and looked up by digest (an equality on a unique index).
"""

from __future__ import annotations

import hashlib
import secrets

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.db.models import Project, Token

#: Random bytes per token (token_urlsafe encodes them as 43 characters).
TOKEN_BYTES = 32


def generate_token() -> str:
    """A new random bearer token."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def hash_token(token: str) -> str:
    """SHA-256 hex digest of ``token``: what the database stores."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_project(*, session: Session, name: str) -> Project:
    """Add a project; flushes (IntegrityError if the name is taken)."""
    project = Project(name=name)
    session.add(project)
    session.flush()
    return project


def get_project_by_name(*, session: Session, name: str) -> Project | None:
    return session.scalars(select(Project).where(Project.name == name)).one_or_none()


def create_token(*, session: Session, project: Project, label: str = "") -> tuple[Token, str]:
    """Add a token of ``project``; returns the row and the clear token (shown once)."""
    clear = generate_token()
    token = Token(project_id=project.id, token_hash=hash_token(clear), label=label)
    session.add(token)
    session.flush()
    return token, clear


def project_for_token(*, session: Session, token: str) -> Project | None:
    """The project owning a valid (not revoked) ``token``, or None."""
    query = (select(Project).join(Token, Token.project_id == Project.id)
             .where(Token.token_hash == hash_token(token), Token.revoked.is_(False)))
    return session.scalars(query).one_or_none()
