"""Signs of life of a job a worker holds: who the worker is, a heartbeat thread, and the
verdict on a lease held by someone else.

A worker is ``host:pid/thread`` (:func:`worker_id`). While it computes, :class:`Heartbeat`
refreshes the job's ``heartbeat_at`` every ``heartbeat_timeout_s / HEARTBEATS_PER_TIMEOUT``
seconds, for as long as the job still holds the worker's lease. A lease's holder is lost
(:func:`holder_lost`) when its heartbeat is older than ``heartbeat_timeout_s``, or at once when
it is a process of this host that no longer exists (a killed pool child, a killed worker whose
neighbour or successor looks): the reaper (:mod:`worker.reaper`) and a claim that finds the
lease held (:func:`verdict_on_held_lease`) both judge by it.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import uuid
from datetime import datetime, timedelta
from pathlib import Path
from typing import Literal

from sqlalchemy import update

from service.db import models
from service.db.models import aware, utcnow
from service.db.session import write_session
from service.lifecycle import RUNNING
from service.settings import Settings

log = logging.getLogger(__name__)

#: The tables of leased jobs.
JobTable = type[models.Run] | type[models.DurabilityAnalysis]
#: Heartbeats per heartbeat timeout (a stale job has missed this many in a row).
HEARTBEATS_PER_TIMEOUT = 5
#: What a claim does with a message whose job's lease someone else holds.
HeldLease = Literal["take_over", "live_holder", "lost_holder"]


def worker_id() -> str:
    """``host:pid/thread`` of the calling process and thread."""
    return f"{socket.gethostname()}:{os.getpid()}/{threading.current_thread().name}"


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host exists and is not a zombie."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: it exists
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:  # no /proc (not Linux) or gone meanwhile
        return Path(f"/proc/{pid}").exists() or not Path("/proc/self").exists()
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"


def dead_here(worker: str) -> bool:
    """Whether ``worker`` (``host:pid/thread``) names a process of this host that is gone.
    A worker of another host, or an id that is not ours, is never judged dead here."""
    host, _, rest = worker.partition(":")
    pid = rest.partition("/")[0]
    return host == socket.gethostname() and pid.isdigit() and not _pid_alive(int(pid))


def holder_lost(job: models.LeasedJob, settings: Settings, now: datetime | None = None
                ) -> bool:
    """Whether the holder of ``job``'s lease is lost: a process of this host that is gone, or
    a heartbeat older than ``heartbeat_timeout_s``."""
    if dead_here(job.worker):
        return True
    beat = aware(job.heartbeat_at)
    cutoff = (now or utcnow()) - timedelta(seconds=settings.heartbeat_timeout_s)
    return beat is None or beat < cutoff


def verdict_on_held_lease(job: models.LeasedJob, settings: Settings, retry: bool) -> HeldLease:
    """What a claim does when the lease of its job is held: a message retried after a
    database outage takes the lease over (its own earlier execution held it; nobody's fault,
    no attempt counted); a copy of a message whose holder is alive is a duplicate, skipped
    (the broker delivered it twice, or redelivered a long chunk after its visibility timeout);
    otherwise the holder was lost (a new attempt)."""
    if retry:
        return "take_over"
    return "lost_holder" if holder_lost(job, settings) else "live_holder"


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
