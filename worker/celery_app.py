"""The Celery application of hypodyn workers, built from :class:`~service.settings.Settings`.

Start a worker with ``celery -A worker.celery_app worker -Q sweeps`` (or ``hypodyn worker``),
one pool per queue in production: ``mesh`` for short work, ``sweeps`` for sweep chunks.
Every setting below answers an item of docs/reliability.md (its checklist §4 and baseline §6);
the reasons are next to them, and a bare ``§n`` in this module is a section of that document.

This module also holds the Celery side of the outbox: :class:`CeleryTransport` sends outbox
rows to the broker; a worker registers it when it starts, and ``hypodyn serve`` in distributed
mode through :mod:`worker.runtime`.
"""

from __future__ import annotations

import logging
import os
import weakref
from typing import Any

from celery import Celery, bootsteps
from celery.signals import worker_init, worker_process_init
from kombu.entity import Exchange, Queue

from service.db.session import reset_engines
from service.outbox import QUEUES, RUN_CHUNK_TASK, TASKS, set_transport
from service.settings import Settings
from worker.reaper import reap

log = logging.getLogger(__name__)

#: Soft and hard task time limits as fractions of the visibility timeout: the soft limit lets a
#: chunk fail cleanly, the hard one kills it, both before Redis would redeliver it (§4.1).
SOFT_LIMIT_FRACTION = 0.75
HARD_LIMIT_FRACTION = 0.9
#: A pool child past this resident size is replaced after its task (numpy fragments memory).
MAX_MEMORY_PER_CHILD_KIB = 2 * 1024 * 1024
#: Warm-shutdown grace before a cold shutdown (≈ the orchestrator's SIGTERM grace period).
SOFT_SHUTDOWN_TIMEOUT_S = 30.0


def time_limits(visibility_timeout_s: float) -> tuple[float, float]:
    """(soft, hard) task time limits, s: soft < hard < visibility timeout."""
    return (SOFT_LIMIT_FRACTION * visibility_timeout_s,
            HARD_LIMIT_FRACTION * visibility_timeout_s)


_app_settings: weakref.WeakKeyDictionary[Celery, Settings] = weakref.WeakKeyDictionary()


def _queue(name: str) -> Queue:
    """A queue with its own direct exchange and routing key (no default-exchange sharing)."""
    return Queue(name, Exchange(name, type="direct"), routing_key=name)


def app_settings(app: Celery) -> Settings:
    """The Settings an app was made from (from the environment for a foreign app)."""
    return _app_settings.get(app) or Settings()


def celery_config(settings: Settings) -> dict[str, Any]:
    """The Celery configuration for ``settings`` (plain data, for inspection and tests)."""
    vt = settings.visibility_timeout_s
    soft, hard = time_limits(vt)
    return {
        # Late ack: a task that was running when its worker died is delivered again. Our jobs
        # are idempotent (lease + unique rows), so a rerun is harmless (§4.1, §4.3).
        "task_acks_late": True,
        # A killed pool child (SIGKILL, OOM) requeues its task too; the attempt cap in our
        # database (max_attempts → failed_resource) stops the message loop (§4.1).
        "task_reject_on_worker_lost": True,
        # Reserve one task per process, and only when a process is free (Redis, ≥ 5.6):
        # nothing ages in a prefetch buffer towards the visibility timeout (§4.2).
        "worker_prefetch_multiplier": 1,
        "worker_disable_prefetch": True,
        # Short mesh work and long sweep chunks on separate queues and worker pools (§4.2).
        "task_queues": tuple(_queue(q) for q in QUEUES),
        "task_default_queue": TASKS[RUN_CHUNK_TASK].queue,
        "task_routes": {name: {"queue": route.queue} for name, route in TASKS.items()},
        # Redis redelivers an unacked message after the visibility timeout; it must exceed
        # the longest task, in all three places (the shortest wins, §4.1). Abandoned messages
        # are looked for every tenth of it (kombu's default sweep is every 100 s).
        "broker_transport_options": {"visibility_timeout": vt,
                                     "unacked_restore_interval": max(1, min(60, vt // 10)),
                                     "unacked_restore_throttle": 1},
        "result_backend_transport_options": {"visibility_timeout": vt},
        "visibility_timeout": vt,
        "task_soft_time_limit": soft,
        "task_time_limit": hard,
        # A task running when the broker connection drops is cancelled (and redelivered),
        # not left running while a copy runs elsewhere (§4.1).
        "worker_cancel_long_running_tasks_on_connection_loss": True,
        "worker_soft_shutdown_timeout": SOFT_SHUTDOWN_TIMEOUT_S,
        "worker_max_memory_per_child": MAX_MEMORY_PER_CHILD_KIB,
        # Our database is the store of record; nobody reads Celery results (§4.5).
        "task_ignore_result": True,
        "result_backend": None,
        "task_serializer": "json",
        "result_serializer": "json",
        "accept_content": ["json"],
        "result_accept_content": ["json"],
        "broker_connection_retry_on_startup": True,
        "enable_utc": True,
        "timezone": "UTC",
    }


class ReaperStep(bootsteps.StartStopStep):
    """The reaper in the worker's main process, on the worker's timer: with the prefork pool
    that is the event loop's timer, so a pass never runs while the pool forks a child. (A
    reaper *thread* caught holding the psycopg import lock at fork() left the replacement
    child deadlocked on its first import.) Every worker runs one; concurrent passes are safe,
    each transition re-checks its rows under their locks."""

    requires = ("celery.worker.components:Timer",)

    def __init__(self, parent: Any, **kwargs: Any) -> None:
        super().__init__(parent, **kwargs)
        self._entry: Any = None

    def start(self, parent: Any) -> None:
        settings = app_settings(parent.app)
        if settings.broker_url is not None:
            self._entry = parent.timer.call_repeatedly(settings.reaper_interval_s, reap,
                                                       (settings,))

    def stop(self, parent: Any) -> None:
        if self._entry is not None:
            self._entry.cancel()
            self._entry = None

    def terminate(self, parent: Any) -> None:
        self.stop(parent)


def make_celery(settings: Settings, *, set_as_current: bool = True) -> Celery:
    """A Celery app for ``settings`` (broker ``settings.broker_url``; ``memory://`` when unset,
    so importing works in embedded mode), with the hypodyn tasks and the reaper step."""
    app = Celery("hypodyn", broker=settings.broker_url or "memory://",
                 include=["worker.tasks"], set_as_current=set_as_current)
    app.conf.update(celery_config(settings))
    _app_settings[app] = settings
    app.steps["worker"].add(ReaperStep)
    return app


class CeleryTransport:
    """The outbox transport of distributed mode: each row becomes a Celery message on its
    queue, with its deterministic task id. Sending uses a Celery app of this process (one per
    process id and broker: none crosses a fork)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._apps: dict[int, Celery] = {}

    def send(self, task: str, kwargs: dict[str, Any], *, task_id: str, queue: str,
             attempt: int) -> None:
        pid = os.getpid()
        if pid not in self._apps:
            self._apps[pid] = make_celery(self.settings, set_as_current=False)
        self._apps[pid].send_task(task, kwargs=kwargs, task_id=task_id, queue=queue)


@worker_init.connect
def _send_through_the_broker(sender: Any, **_: Any) -> None:
    """A Celery worker sends the messages its jobs write (the next chunk of a run) to its
    broker; its pool children inherit the transport."""
    set_transport(CeleryTransport(app_settings(sender.app)))


@worker_process_init.connect
def _fresh_engines(**_: Any) -> None:
    """Engines must not cross fork(): a pool child forgets those of its parent."""
    reset_engines()


#: The app of ``celery -A worker.celery_app worker``, from the environment (HYPODYN_*).
app = make_celery(Settings())
