"""Getting work to workers: the task table and the transactional outbox.

Work is written as :class:`~service.db.models.OutboxMessage` rows in the same transaction as
the jobs it concerns (:func:`enqueue`); :func:`dispatch_pending` sends them *after* that
commit, so a message never names a row that was rolled back and a committed job always has
its message (docs/reliability.md §2.1). Rows nobody could send (no transport, broker down)
are sent by the next reaper pass. A worker's claim acknowledges the row of the message it
received (:func:`acknowledge`); a row dispatched but never acknowledged whose message the
transport no longer holds (:meth:`Transport.in_flight`) was lost, and the reaper sends its job
again (``worker.reaper``). Dispatched rows are deleted after ``outbox_retention_s``
(:func:`prune_dispatched`).

Sending goes through a :class:`Transport` that the process *registers*: the embedded pool
(in-process threads) or the Celery producer (a broker). The service never imports either;
the worker package registers its transport when it starts (``worker.embedded``,
``worker.celery_app``), and ``hypodyn serve`` asks the installed runtime to do so
(:mod:`service.runtime`).

Task ids are deterministic, ``<job id>:<chunk>:<attempt>`` for a run chunk and
``<analysis id>:durability:<attempt>`` for a durability analysis (attempt: the job's dispatch
generation), so a redelivered message is recognisable and a stale one can be skipped.
"""

from __future__ import annotations

import logging
import threading
import uuid
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Protocol

from sqlalchemy import delete, select, update
from sqlalchemy.orm import Session

from service.db import models
from service.db.models import aware, utcnow
from service.db.session import write_session
from service.settings import Settings

log = logging.getLogger(__name__)

#: One chunk of a run: a few sweep points, or the whole modes or LTI analysis.
RUN_CHUNK_TASK = "hypodyn.run_chunk"
#: A durability analysis of stored per-tooth force histories.
DURABILITY_TASK = "hypodyn.durability"


@dataclass(frozen=True)
class TaskRoute:
    """Where a task goes: its queue, the payload key of the job it concerns, and the format
    of its deterministic task id (filled from the payload)."""

    queue: str
    job_key: str
    id_format: str

    def task_id(self, payload: dict[str, Any]) -> str:
        """The task id of a message with ``payload``."""
        return self.id_format.format(**payload)


#: Every task: short work (durability) and long sweeps never share a worker pool, so a sweep
#: cannot starve the short jobs behind it.
TASKS: dict[str, TaskRoute] = {
    RUN_CHUNK_TASK: TaskRoute(queue="sweeps", job_key="run_id",
                              id_format="{run_id}:{chunk}:{attempt}"),
    DURABILITY_TASK: TaskRoute(queue="mesh", job_key="analysis_id",
                               id_format="{analysis_id}:durability:{attempt}"),
}
#: The queues, sorted.
QUEUES: tuple[str, ...] = tuple(sorted({route.queue for route in TASKS.values()}))
#: Outbox rows sent per transaction.
DISPATCH_BATCH = 200


def attempt_of(task_id: str | None) -> int | None:
    """The attempt (dispatch generation) a task id was sent for; None for a foreign id."""
    parts = (task_id or "").split(":")
    return int(parts[2]) if len(parts) == 3 and parts[2].isdigit() else None


def enqueue(session: Session, task: str, payload: dict[str, Any]) -> models.OutboxMessage:
    """Add a message for ``task`` (sent by :func:`dispatch_pending` after the commit)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r} (known: {', '.join(TASKS)})")
    message = models.OutboxMessage(task=task, payload=payload,
                                   task_id=TASKS[task].task_id(payload))
    session.add(message)
    return message


def chunk_task_id(run_id: uuid.UUID, chunk: int, generation: int) -> str:
    """The task id of the message of chunk ``chunk`` of a run at its ``generation``."""
    return TASKS[RUN_CHUNK_TASK].task_id(
        {"run_id": run_id, "chunk": chunk, "attempt": generation})


def durability_task_id(analysis_id: uuid.UUID, generation: int) -> str:
    """The task id of the message of a durability analysis at its ``generation``."""
    return TASKS[DURABILITY_TASK].task_id({"analysis_id": analysis_id, "attempt": generation})


def acknowledge(session: Session, task_id: str | None) -> None:
    """Record that a worker received the message ``task_id`` (whatever its claim decides);
    in the claim's transaction."""
    if task_id:
        session.execute(update(models.OutboxMessage).where(
            models.OutboxMessage.task_id == task_id, models.OutboxMessage.acked_at.is_(None),
        ).values(acked_at=utcnow()).execution_options(synchronize_session=False))


def unacknowledged(session: Session) -> dict[str, datetime | None]:
    """Task id → dispatch time (None: not sent yet) of every row no claim acknowledged."""
    rows = session.execute(select(models.OutboxMessage.task_id,
                                  models.OutboxMessage.dispatched_at).where(
        models.OutboxMessage.acked_at.is_(None)))
    found: dict[str, datetime | None] = {}
    for task_id, dispatched in rows:
        known = found.get(task_id)
        if task_id not in found or dispatched is None:
            found[task_id] = aware(dispatched)
        elif known is not None and aware(dispatched) > known:  # type: ignore[operator]
            found[task_id] = aware(dispatched)
    return found


def prune_dispatched(session: Session, before: datetime) -> int:
    """Delete the rows dispatched before ``before`` (acknowledged or not: the reaper judges a
    live job by the broker, not by old rows); the number deleted."""
    result = session.execute(delete(models.OutboxMessage).where(
        models.OutboxMessage.dispatched_at < before).execution_options(
        synchronize_session=False))
    return int(getattr(result, "rowcount", 0) or 0)


def enqueue_chunk(session: Session, run: models.Run, chunk: int) -> models.OutboxMessage:
    """Queue chunk ``chunk`` of ``run`` at the run's current generation."""
    return enqueue(session, RUN_CHUNK_TASK,
                   {"run_id": str(run.id), "chunk": chunk, "attempt": run.generation})


def enqueue_durability(session: Session, analysis: models.DurabilityAnalysis
                       ) -> models.OutboxMessage:
    """Queue ``analysis`` at its current generation."""
    return enqueue(session, DURABILITY_TASK,
                   {"analysis_id": str(analysis.id), "attempt": analysis.generation})


def pending_jobs(session: Session, task: str) -> set[uuid.UUID]:
    """Ids of the jobs of ``task`` that have an unsent message."""
    key = TASKS[task].job_key
    rows = session.scalars(select(models.OutboxMessage.payload).where(
        models.OutboxMessage.dispatched_at.is_(None), models.OutboxMessage.task == task))
    return {uuid.UUID(str(p[key])) for p in rows if key in p}


# --------------------------------------------------------------------------------------------
# Transports
# --------------------------------------------------------------------------------------------


class Transport(Protocol):
    """Something that delivers a task to a worker (the embedded pool, a Celery producer)."""

    def send(self, task: str, kwargs: dict[str, Any], *, task_id: str, queue: str,
             attempt: int) -> None:
        """Deliver ``task(**kwargs)``; raise if it could not be handed over."""

    def in_flight(self) -> frozenset[str] | None:
        """The task ids of every message the transport holds (waiting, reserved or running);
        None if it cannot tell (the reaper then never takes a message for lost)."""


_transport: Transport | None = None
_transport_lock = threading.Lock()


def set_transport(transport: Transport) -> None:
    """Make ``transport`` this process's way of sending work (replacing any other)."""
    global _transport
    with _transport_lock:
        _transport = transport


def clear_transport(transport: Transport) -> None:
    """Stop sending through ``transport`` (if it is the registered one)."""
    global _transport
    with _transport_lock:
        if _transport is transport:
            _transport = None


def current_transport() -> Transport | None:
    """The registered transport, or None."""
    return _transport


def _dispatch_batch(settings: Settings, transport: Transport) -> tuple[int, bool]:
    with write_session(settings) as session:
        rows = session.scalars(
            select(models.OutboxMessage).where(models.OutboxMessage.dispatched_at.is_(None))
            .order_by(models.OutboxMessage.created, models.OutboxMessage.id)
            .limit(DISPATCH_BATCH).with_for_update(skip_locked=True)).all()
        for n, row in enumerate(rows):
            route = TASKS.get(row.task)
            if route is None:
                log.error("outbox %s: unknown task %r, dropped", row.id, row.task)
            else:
                try:
                    kwargs = {k: v for k, v in row.payload.items() if k != "attempt"}
                    transport.send(row.task, kwargs, task_id=route.task_id(row.payload),
                                   queue=route.queue, attempt=int(row.payload["attempt"]))
                except Exception:
                    log.warning("outbox: sending failed, %d rows left for the reaper",
                                len(rows) - n, exc_info=True)
                    return n, False  # the rows sent so far commit as dispatched
            row.dispatched_at = models.utcnow()
        return len(rows), len(rows) == DISPATCH_BATCH


def dispatch_pending(settings: Settings) -> int:
    """Send every unsent outbox row through the registered transport (call it after the
    commit that wrote them); the number sent. Concurrent callers never send a row twice (rows
    locked, SKIP LOCKED). Without a transport nothing is sent: an embedded pool drains the
    outbox when it starts, and in distributed mode the workers' reaper sends what is left."""
    transport = _transport
    if transport is None:
        if settings.mode == "distributed":
            log.debug("outbox: no transport registered in this process; the reaper sends")
        return 0
    sent = 0
    while True:
        n, more = _dispatch_batch(settings, transport)
        sent += n
        if not more:
            return sent
