"""Idempotency keys: a creating request sent again with the same key gets the first answer.

The one home of the rule for every creating POST (designs, LTCA uploads, studies, durability,
cancel, resubmit). A key belongs to a project; its :class:`~service.db.models.IdempotencyRecord`
holds the request it was first used for (method, path and :func:`request_hash`) and the answer
given:

* the same key with the same request → the stored answer, replayed (the API answers 200);
* the same key with another body, method or path → :class:`KeyReused` (409);
* a new key → :func:`claim` inserts its record (the answer still empty) in a savepoint of the
  request's transaction, the work follows in the same transaction, and :func:`Claim.answer`
  fills in the answer before the commit. So a record is only ever seen with its answer, and a
  request that fails (4xx, crash) leaves no record: the key may be used again.

Race-safe: on PostgreSQL a concurrent request with the same key blocks on the unique index
``(project_id, key)`` until the first commits, then fails to insert and reads the winner's
record (replay or 409, never the other request's resource); if the first rolled back, its
insert goes through. On SQLite write transactions are serialized (``BEGIN IMMEDIATE``), so the
second request finds the record at once. Records are kept with their project.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.db.models import IdempotencyRecord

#: Longest key accepted, characters.
MAX_KEY_LENGTH = 200
KEY_RULE = f"1 to {MAX_KEY_LENGTH} printable ASCII characters"


class KeyReused(Exception):
    """The key was used for another request (409); the message says which."""


class KeyInProgress(Exception):
    """The key's first request has not finished (a record without its answer)."""


def key_problem(key: str) -> str | None:
    """Why ``key`` is not a valid Idempotency-Key, or None."""
    if not 1 <= len(key) <= MAX_KEY_LENGTH:
        return f"must be {KEY_RULE}, got {len(key)} characters"
    bad = next((c for c in key if not " " <= c <= "~"), None)
    if bad is not None:
        return f"must be {KEY_RULE}: {bad!r} is not"
    return None


def request_hash(method: str, path: str, query: Sequence[tuple[str, str]] = (),
                 body: Any = None) -> str:
    """SHA-256 hex of a request: method, path, query pairs (sorted) and ``body`` (any JSON
    value, canonical: keys sorted, no whitespace; the parsed, validated body, so that key
    order and spacing do not make two equal requests differ)."""
    canonical = json.dumps({"method": method.upper(), "path": path,
                            "query": sorted([k, v] for k, v in query), "body": body},
                           sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                           allow_nan=False)
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()


@dataclass(frozen=True)
class Replay:
    """The stored answer to an earlier request with the same key."""

    status_code: int
    body: dict[str, Any]


@dataclass
class Claim:
    """A key claimed by this request: :meth:`answer` records the answer before the commit."""

    session: Session
    record: IdempotencyRecord

    def answer(self, status_code: int, body: Mapping[str, Any]) -> None:
        """Store the answer (``body`` JSON-serializable) in the request's transaction."""
        self.record.status_code = status_code
        self.record.response = dict(body)
        self.session.flush()


def _record(session: Session, project_id: uuid.UUID, key: str) -> IdempotencyRecord | None:
    return session.scalars(select(IdempotencyRecord).where(
        IdempotencyRecord.project_id == project_id, IdempotencyRecord.key == key)
        .execution_options(populate_existing=True)).one_or_none()


def _replay(record: IdempotencyRecord, method: str, path: str, digest: str) -> Replay:
    if record.method != method.upper() or record.path != path:
        raise KeyReused(f"Idempotency-Key was already used for another request "
                        f"({record.method} {record.path}); use a new key for each request")
    if record.request_hash != digest:
        raise KeyReused(f"Idempotency-Key was already used for {record.method} {record.path} "
                        "with a different body or query; use a new key for each request")
    if record.status_code is None or record.response is None:
        raise KeyInProgress("a request with this Idempotency-Key is still in progress")
    return Replay(record.status_code, dict(record.response))


def lookup(session: Session, *, project_id: uuid.UUID, key: str, method: str, path: str,
           digest: str) -> Replay | None:
    """The stored answer for this key and request, None for an unused key.

    Raises
    ------
    KeyReused
        If the key was used for another request.
    """
    record = _record(session, project_id, key)
    return None if record is None else _replay(record, method, path, digest)


def claim(session: Session, *, project_id: uuid.UUID, key: str, method: str, path: str,
          digest: str) -> Replay | Claim:
    """The stored answer (a replay), or the key claimed for this request (do the work, then
    :meth:`Claim.answer`, then commit).

    Raises
    ------
    KeyReused
        If the key was used for another request (also by a concurrent one that won).
    """
    replay = lookup(session, project_id=project_id, key=key, method=method, path=path,
                    digest=digest)
    if replay is not None:
        return replay
    record = IdempotencyRecord(id=uuid.uuid4(), project_id=project_id, key=key,
                               method=method.upper(), path=path, request_hash=digest)
    try:
        with session.begin_nested():
            session.add(record)
            session.flush()
    except IntegrityError:  # a concurrent request with this key committed first
        winner = _record(session, project_id, key)
        if winner is None:
            raise
        return _replay(winner, method, path, digest)
    return Claim(session, record)

