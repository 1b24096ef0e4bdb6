"""Celery tasks: one per entry of the task table (:data:`worker.jobs.JOBS`), thin.

A task takes ids, runs :func:`worker.jobs.run_job` with the attempt its task id names, and
returns the outcome (nothing reads it: results stay in our database). A database outage
(``OperationalError``) is retried with exponential backoff, at most
:data:`~worker.jobs.RETRY_BACKOFF_MAX_S` apart, until the database is back.
"""

from __future__ import annotations

from typing import Any

from celery import Task

from service.outbox import attempt_of
from worker.celery_app import app, app_settings
from worker.jobs import JOBS, RETRIED_ERRORS, RETRY_BACKOFF_MAX_S, run_job


def _task(name: str) -> Task[Any, str]:
    def run(self: Task[Any, Any], /, **kwargs: Any) -> str:
        return run_job(app_settings(self.app), name, kwargs, attempt_of(self.request.id),
                       retry=bool(self.request.retries))

    run.__name__ = run.__qualname__ = name.rsplit(".", 1)[-1]
    run.__doc__ = f"The Celery task {name!r} (see worker.jobs)."
    task: Task[Any, str] = app.task(name=name, bind=True, autoretry_for=RETRIED_ERRORS,
                                    retry_backoff=True, retry_backoff_max=int(RETRY_BACKOFF_MAX_S),
                                    max_retries=None)(run)
    return task


#: The registered tasks by name.
TASKS: dict[str, Task[Any, str]] = {name: _task(name) for name in JOBS}
