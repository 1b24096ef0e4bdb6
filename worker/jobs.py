"""The task table: every task a worker runs, by name, for Celery and the embedded pool alike.

Each :class:`Job` runs one message (its keyword arguments and the attempt its task id names)
and knows how to record an unexpected failure of its job. :func:`run_job` is the one policy
both executors apply:

* the job's own outcome (``"succeeded"``, ``"done"``, ``"failed"``, ``"skipped: …"``, …) is
  returned and logged; input, solver and resource errors were already recorded by the job;
* a database outage (``sqlalchemy.exc.OperationalError``) is nobody's fault and propagates:
  the executor retries the message with backoff until the database is back (the database is
  the store of record: a task given up before its claim would leave its job waiting);
* any other unexpected error ends the job ``failed`` with the error, best effort.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy.exc import OperationalError

from service.outbox import DURABILITY_TASK, RUN_CHUNK_TASK, TASKS
from service.settings import Settings
from worker.chunk import execute_chunk, fail_run
from worker.durability import execute_durability, fail_analysis

log = logging.getLogger(__name__)

#: The exceptions an executor retries (with backoff, without limit) instead of failing a job.
RETRIED_ERRORS: tuple[type[Exception], ...] = (OperationalError,)
#: Longest pause between two retries of a message during a database outage, s: short, so
#: that the retry reaches its job soon after the database is back (before the reaper's grace
#: after an outage ends, ``worker.reaper``); a retry that finds the database still down costs
#: one failed connection.
RETRY_BACKOFF_MAX_S = 5.0


@dataclass(frozen=True)
class Job:
    """How to run one task's message, and how to record its unexpected failure."""

    execute: Callable[[Settings, dict[str, Any], int | None, bool], str]
    fail: Callable[[Settings, dict[str, Any], BaseException], None]


#: Every task by name (the names and queues are :data:`service.outbox.TASKS`).
JOBS: dict[str, Job] = {
    RUN_CHUNK_TASK: Job(
        execute=lambda s, kw, attempt, retry: execute_chunk(
            s, kw["run_id"], int(kw["chunk"]), attempt=attempt, retry=retry),
        fail=lambda s, kw, exc: fail_run(s, kw["run_id"], exc)),
    DURABILITY_TASK: Job(
        execute=lambda s, kw, attempt, retry: execute_durability(
            s, kw["analysis_id"], attempt=attempt, retry=retry),
        fail=lambda s, kw, exc: fail_analysis(s, kw["analysis_id"], exc)),
}
if set(JOBS) != set(TASKS):  # pragma: no cover - a programming error
    raise RuntimeError("worker.jobs.JOBS must cover service.outbox.TASKS exactly")


def run_job(settings: Settings, task: str, kwargs: dict[str, Any], attempt: int | None,
            retry: bool = False) -> str:
    """Run one message of ``task`` (see the module docstring for the policy); its outcome.
    ``retry``: the message is being run again after a database outage.

    Raises
    ------
    OperationalError
        During a database outage: retry the message later.
    """
    job = JOBS[task]
    try:
        outcome = job.execute(settings, kwargs, attempt, retry)
    except RETRIED_ERRORS:
        raise
    except Exception as exc:
        log.exception("%s %s (attempt %s) failed", task, kwargs, attempt)
        job.fail(settings, kwargs, exc)
        return "failed"
    log.info("%s %s (attempt %s): %s", task, kwargs, attempt, outcome)
    return outcome


def retry_delay(retries: int) -> float:
    """Seconds before retry number ``retries`` (0-based) of a message: 1, 2, 4, … capped at
    :data:`RETRY_BACKOFF_MAX_S` (the exponent is capped too: no overflow, however long an
    outage lasts)."""
    return float(min(RETRY_BACKOFF_MAX_S, 2.0 ** min(retries, 16)))
