"""Celery tasks: thin. They take ids, delegate to :mod:`worker.jobs` and record what the jobs
could not (style.md §4, §6 item 13). Results stay in our database; nothing is returned to
Celery. A database outage (``OperationalError``) is retried with backoff; any other error ends
the run ``failed`` with the message (the soft time limit included)."""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy.exc import OperationalError

from service.dispatch import DURABILITY_TASK, MESH_TASK, attempt_of
from service.studies import RUN_CHUNK_TASK
from worker import durability, jobs
from worker.celery_app import app, app_settings

log = logging.getLogger(__name__)

#: A database outage is retried with backoff (≤ 60 s apart) until the database is back: it is
#: the store of record, no task can progress without it, and a task given up before its claim
#: would leave its run waiting for a message that no longer exists.
RETRY: dict[str, Any] = {"autoretry_for": (OperationalError,), "retry_backoff": True,
                         "retry_backoff_max": 60, "max_retries": None}


@app.task(name=RUN_CHUNK_TASK, bind=True, **RETRY)
def run_chunk(self: Any, run_id: str, chunk: int) -> str:
    """Compute chunk ``chunk`` of run ``run_id`` (task id ``<run_id>:<chunk>:<attempt>``)."""
    settings = app_settings(self.app)
    try:
        outcome = jobs.execute_chunk(settings, run_id, chunk, attempt=attempt_of(self.request.id))
    except OperationalError:
        raise
    except Exception as exc:
        log.exception("run %s chunk %d (task %s)", run_id, chunk, self.request.id)
        jobs.fail_unexpected(settings, run_id, exc)
        return "failed"
    log.info("run %s chunk %d (task %s): %s", run_id, chunk, self.request.id, outcome)
    return outcome


@app.task(name=MESH_TASK, bind=True, **RETRY)
def synthesize_mesh(self: Any, dataset_id: str, model: str = "multi",
                    torque: float | None = None) -> str:
    """Synthesize and cache the mesh parameters of LTCA dataset ``dataset_id``."""
    try:
        return jobs.synthesize_mesh(app_settings(self.app), dataset_id, model, torque)
    except OperationalError:
        raise
    except ValueError as exc:  # the solver's input errors
        log.warning("dataset %s (task %s): %s", dataset_id, self.request.id, exc)
        return "failed"


@app.task(name=DURABILITY_TASK, bind=True, **RETRY)
def durability_analysis(self: Any, analysis_id: str) -> str:
    """Compute durability analysis ``analysis_id`` from its stored tooth histories (task id
    ``<analysis_id>:durability:<attempt>``)."""
    settings = app_settings(self.app)
    try:
        outcome = durability.execute_durability(settings, analysis_id,
                                                attempt=attempt_of(self.request.id))
    except OperationalError:
        raise
    except Exception as exc:
        log.exception("durability %s (task %s)", analysis_id, self.request.id)
        durability.fail_unexpected_analysis(settings, analysis_id, exc)
        return "failed"
    log.info("durability %s (task %s): %s", analysis_id, self.request.id, outcome)
    return outcome
