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

import redis
from celery import Celery, bootsteps
from celery.signals import worker_init, worker_process_init
from celery.worker import state as worker_state
from celery.worker.consumer import Consumer
from kombu.entity import Exchange, Queue

from service.db.session import reset_engines
from service.outbox import QUEUES, RUN_CHUNK_TASK, TASKS, set_transport
from service.settings import Settings
from worker.broker import redis_task_ids
from worker.heartbeat import worker_id
from worker.reaper import reap, release_leases

log = logging.getLogger(__name__)

#: Seconds between the soft task time limit (the task fails cleanly) and the hard one (its
#: process is killed). Neither derives from the visibility timeout any more: a chunk that
#: outlives it is delivered again, and the copy's claim skips it while the holder's
#: heartbeat is fresh (§2.2).
HARD_LIMIT_GRACE_S = 60.0
#: A pool child past this resident size is replaced after its task (numpy fragments memory).
MAX_MEMORY_PER_CHILD_KIB = 2 * 1024 * 1024
#: Warm-shutdown grace before a cold shutdown (≈ the orchestrator's SIGTERM grace period).
SOFT_SHUTDOWN_TIMEOUT_S = 30.0


def time_limits(settings: Settings) -> tuple[float, float]:
    """(soft, hard) task time limits, s."""
    return settings.chunk_time_limit_s, settings.chunk_time_limit_s + HARD_LIMIT_GRACE_S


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
    soft, hard = time_limits(settings)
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
        # Redis redelivers an unacked message after the visibility timeout, set in all three
        # places (the shortest wins, §4.1); a copy of a chunk still computed is skipped at its
        # claim. Abandoned messages are looked for every tenth of it (kombu's default sweep
        # is every 100 s); the reaper finds a lost worker much sooner (§2.4).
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
        # ... and a worker that lost its broker connection lets go of its jobs at once (§2.4)
        "worker_consumer": f"{__name__}:ReleasingConsumer",
        # Our database is the store of record; nobody reads Celery results (§4.5).
        "task_ignore_result": True,
        "result_backend": None,
        "task_serializer": "json",
        "result_serializer": "json",
        "accept_content": ["json"],
        "result_accept_content": ["json"],
        "broker_connection_retry_on_startup": True,
        # Task events (sent, received, started, succeeded, failed), so Flower and
        # `celery events` show every task; monitoring only, nothing in hypodyn reads them
        # (docs/operations.md).
        "worker_send_task_events": True,
        "task_send_sent_event": True,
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
            # a worker announces itself with a pass at once: leases held by processes of this
            # host that are gone (the worker it replaces) are requeued now, nothing else
            log.info("worker %s starting: reaper every %g s", worker_id(),
                     settings.reaper_interval_s)
            reap(settings)
            self._entry = parent.timer.call_repeatedly(settings.reaper_interval_s, reap,
                                                       (settings,))

    def stop(self, parent: Any) -> None:
        if self._entry is not None:
            self._entry.cancel()
            self._entry = None

    def terminate(self, parent: Any) -> None:
        self.stop(parent)


def _held_by_this_worker() -> list[tuple[str, dict[str, Any], str]]:
    """(task name, keyword arguments, worker-id prefix of the pool process) of every hypodyn
    task this worker runs now."""
    host = worker_id().partition(":")[0]
    return [(r.name, dict(r.kwargs or {}), f"{host}:{r.worker_pid}/")
            for r in tuple(worker_state.active_requests)
            if r.name in TASKS and r.worker_pid is not None]


class ReleasingConsumer(Consumer):
    """The worker's consumer, which lets go of its jobs when the broker connection drops:
    Celery then cancels the tasks this worker runs
    (``worker_cancel_long_running_tasks_on_connection_loss``; their messages cannot be
    acknowledged any more), and this consumer ``redispatch``es the jobs they held, so they go
    out again as soon as the broker is back (the reaper sends the outbox), instead of waiting
    for their holders to be judged lost (§2.4). The tasks are read before Celery cancels
    them (cancelling forgets them)."""

    def on_connection_error_after_connected(self, exc: Exception) -> None:
        held = _held_by_this_worker()
        super().on_connection_error_after_connected(exc)
        if not held:
            return
        try:
            release_leases(app_settings(self.app), held,
                           "its worker lost the broker connection")
        except Exception:  # the reaper's judgement of lost holders remains the backstop
            log.warning("could not release the leases of %d tasks", len(held), exc_info=True)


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

    def in_flight(self) -> frozenset[str] | None:
        """Task ids the broker holds (queued, or delivered within a heartbeat timeout and
        unacknowledged); None when it cannot tell (not Redis, or Redis unreachable)."""
        url = self.settings.broker_url
        if url is None or not url.startswith(("redis://", "rediss://", "unix://")):
            return None
        try:
            return redis_task_ids(url, QUEUES, self.settings.heartbeat_timeout_s)
        except redis.RedisError as exc:
            log.info("broker: cannot list its messages (%s)", exc)
            return None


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
