"""Signs of life of a job a worker holds: who the worker is, and a heartbeat thread.

A worker is ``host:pid/thread`` (:func:`worker_id`). While it computes, :class:`Heartbeat`
refreshes the job's ``heartbeat_at`` every ``heartbeat_timeout_s / HEARTBEATS_PER_TIMEOUT``
seconds, for as long as the job still holds the worker's lease; the reaper (:mod:`worker.reaper`)
takes a job whose heartbeat is older than ``heartbeat_timeout_s`` for a lost worker.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import uuid

from sqlalchemy import update

from service.db import models
from service.db.session import write_session
from service.lifecycle import RUNNING, utcnow
from service.settings import Settings

log = logging.getLogger(__name__)

#: The tables of leased jobs.
JobTable = type[models.Run] | type[models.DurabilityAnalysis]
#: Heartbeats per heartbeat timeout (a stale job has missed this many in a row).
HEARTBEATS_PER_TIMEOUT = 4


def worker_id() -> str:
    """``host:pid/thread`` of the calling process and thread."""
    return f"{socket.gethostname()}:{os.getpid()}/{threading.current_thread().name}"


class Heartbeat:
    """A thread refreshing ``heartbeat_at`` of a leased job (a run, a durability analysis)
    while it runs under ``token``, until the ``with`` block ends."""

    def __init__(self, settings: Settings, model: JobTable, job_id: uuid.UUID, token: str
                 ) -> None:
        self._settings, self._model, self._job_id, self._token = settings, model, job_id, token
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True,
                                        name=f"heartbeat-{job_id}")

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=30)

    def _beat(self) -> None:
        interval = self._settings.heartbeat_timeout_s / HEARTBEATS_PER_TIMEOUT
        table = self._model
        while not self._stop.wait(interval):
            try:
                with write_session(self._settings) as session:
                    session.execute(update(table).where(
                        table.id == self._job_id, table.state == RUNNING,
                        table.lease == self._token).values(heartbeat_at=utcnow()))
            except Exception:  # a missed beat is not fatal; the reaper is the judge
                log.warning("%s %s: heartbeat failed", table.__tablename__, self._job_id,
                            exc_info=True)
