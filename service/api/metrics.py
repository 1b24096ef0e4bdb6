"""Prometheus metrics of the API: ``GET /metrics`` (prometheus-client's text format).

Two kinds of metric (names and meanings in docs/operations.md):

* **Requests**, measured by :class:`RequestMetrics` around every request:
  ``hypodyn_http_request_duration_seconds`` (histogram by method, route template and status).
* **The queue**, read from the database (and the broker) *at scrape time* by
  :class:`QueueCollector`, one cheap grouped query per table and none per request: jobs per
  state, jobs waiting per queue, outbox rows not yet acknowledged, worker heartbeats, and with a
  Redis broker the length of each queue there.

``/metrics`` is open like ``/health`` unless ``HYPODYN_METRICS_TOKEN`` is set; then it asks for
``Authorization: Bearer <that token>`` (Prometheus' ``authorization`` scrape setting). It shows
counts over every project and no project's names or ids.

Several server processes: set ``PROMETHEUS_MULTIPROC_DIR`` to an empty directory before the
processes start (prometheus-client's multiprocess mode); each process writes its request
samples there and any process's ``/metrics`` reports the sum. The queue gauges come from the
database and are the same whichever process answers.
"""

from __future__ import annotations

import hmac
import logging
import os
import time
from collections.abc import Iterable, Iterator
from datetime import timedelta
from typing import Any

from fastapi import FastAPI, Request, Response, status
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Histogram,
    PlatformCollector,
    ProcessCollector,
    generate_latest,
    multiprocess,
)
from prometheus_client.core import GaugeMetricFamily, Metric
from sqlalchemy import case, func, select
from sqlalchemy.exc import SQLAlchemyError
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.db import models
from service.db.models import aware, utcnow
from service.db.session import session_factory
from service.lifecycle import AnalysisState, RunState, StudyState
from service.outbox import TASKS
from service.settings import Settings

log = logging.getLogger(__name__)

#: Latency buckets, s: from a cached status read (ms) to a large export (tens of s).
LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
#: Methods kept as their own label value (anything else is ``other``).
METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})
#: The route label of a request no route handled (unknown paths, answers given before routing):
#: one value, so scanning for paths cannot grow the label set.
UNMATCHED = "unmatched"
#: Where the run and analysis tables' jobs wait (their task's queue).
RUN_QUEUE = TASKS["hypodyn.run_chunk"].queue
ANALYSIS_QUEUE = TASKS["hypodyn.durability"].queue
#: Kombu's Redis transport keeps priority levels in lists named ``<queue>\x06\x16<level>``
#: beside the queue's own (level 0); Celery's default levels.
REDIS_PRIORITY_LEVELS = (3, 6, 9)
REDIS_PRIORITY_SEP = "\x06\x16"


def multiprocess_dir() -> str | None:
    """prometheus-client's multiprocess directory, if this process runs in that mode."""
    return os.environ.get("PROMETHEUS_MULTIPROC_DIR") or None


# --------------------------------------------------------------------------------------------
# Requests
# --------------------------------------------------------------------------------------------


def route_template(path: str, route_path: object) -> str:
    """The full template of a request to ``path`` that ``route_path`` matched: that path when
    it is whole, else (a route of an included router, whose own path lacks the router's
    prefix) the request's leading segments, which are the static prefix, then the route's.

    >>> route_template("/api/v1/studies/42", "/studies/{study_id}")
    '/api/v1/studies/{study_id}'
    >>> route_template("/api/v1/studies/42", "/api/v1/studies/{study_id}")
    '/api/v1/studies/{study_id}'
    >>> route_template("/nowhere", None)
    'unmatched'
    """
    if not isinstance(route_path, str) or not route_path.startswith("/"):
        return UNMATCHED
    own = route_path.count("/")
    parts = path.split("/")
    if len(parts) - 1 <= own:
        return route_path
    prefix = "/".join(parts[:len(parts) - own])
    return route_path if route_path.startswith(prefix + "/") else prefix + route_path


class RequestMetrics:
    """ASGI middleware timing every HTTP request into ``histogram`` (labels method, route,
    status). The route is the matched template (``/api/v1/studies/{study_id}``), read after
    the app ran; a request answered before routing (the authentication gate's 401, an early
    413 or 503) or by no route is ``unmatched``; a request that raised counts as 500."""

    def __init__(self, app: ASGIApp, histogram: Histogram) -> None:
        self.app = app
        self.histogram = histogram

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        code = 500

        async def send_status(message: Message) -> None:
            nonlocal code
            if message["type"] == "http.response.start":
                code = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        finally:
            method = scope.get("method", "")
            route = route_template(str(scope.get("path", "")),
                                   getattr(scope.get("route"), "path", None))
            self.histogram.labels(method if method in METHODS else "other", route,
                                  str(code)).observe(time.perf_counter() - started)


# --------------------------------------------------------------------------------------------
# The queue, at scrape time
# --------------------------------------------------------------------------------------------


def _gauge(name: str, documentation: str, labels: Iterable[str] = ()) -> GaugeMetricFamily:
    return GaugeMetricFamily(name, documentation, labels=list(labels))


class QueueCollector:
    """The queue gauges, computed when Prometheus scrapes: one grouped query per table (runs,
    analyses, studies, outbox), and a pipeline of ``LLEN`` with a Redis broker. A database
    (or broker) that cannot be reached gives ``hypodyn_database_up 0`` (``hypodyn_broker_up
    0``) and no gauge of it, never an error."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._redis: Any = None

    def collect(self) -> Iterator[Metric]:
        up = _gauge("hypodyn_database_up", "1 if the database answered this scrape, else 0")
        try:
            metrics = list(self._database())
        except SQLAlchemyError as exc:
            log.warning("metrics: database unreachable: %s", exc)
            up.add_metric([], 0.0)
            yield up
        else:
            up.add_metric([], 1.0)
            yield up
            yield from metrics
        if self.settings.broker_url and self.settings.broker_url.startswith(
                ("redis://", "rediss://", "unix://")):
            yield from self._broker(self.settings.broker_url)

    def _database(self) -> Iterator[Metric]:
        now = utcnow()
        fresh_after = now - timedelta(seconds=self.settings.heartbeat_timeout_s)
        waiting = _gauge("hypodyn_queue_jobs_waiting", "jobs of a queue not finished and held "
                         "by no worker (queued, or between two chunks)", ["queue"])
        leased = _gauge("hypodyn_queue_jobs_leased", "jobs of a queue a worker holds the "
                        "lease of", ["queue"])
        fresh = _gauge("hypodyn_jobs_heartbeat_fresh", "leased jobs whose last heartbeat is "
                       "younger than the heartbeat timeout", ["kind"])
        stale = _gauge("hypodyn_jobs_heartbeat_stale", "leased jobs whose last heartbeat is "
                       "older than the heartbeat timeout (the reaper requeues them)", ["kind"])
        newest = _gauge("hypodyn_heartbeat_newest_age_seconds", "seconds since the newest "
                        "heartbeat of a leased job (absent while no job is leased)", ["kind"])
        per_state: list[Metric] = []
        with session_factory(self.settings)() as session:
            for kind, name, table, queue, states in (
                    ("run", "hypodyn_runs", models.Run, RUN_QUEUE, RunState),
                    ("analysis", "hypodyn_analyses", models.DurabilityAnalysis, ANALYSIS_QUEUE,
                     AnalysisState)):
                counts = {s.value: 0 for s in states}
                n_waiting = n_leased = n_fresh = 0
                last = None
                has_lease = table.lease.is_not(None)
                query = select(
                    table.state, has_lease, func.count(),
                    func.sum(case((has_lease & (table.heartbeat_at >= fresh_after), 1),
                                  else_=0)),
                    func.max(table.heartbeat_at)).group_by(table.state, has_lease)
                for state, leased_rows, n, n_beat, beat in session.execute(query):
                    counts[state] = counts.get(state, 0) + int(n)
                    if leased_rows:
                        n_leased += int(n)
                        n_fresh += int(n_beat or 0)
                        beat = aware(beat)
                        if beat is not None and (last is None or beat > last):
                            last = beat
                    elif state in ("queued", "running"):
                        n_waiting += int(n)
                gauge = _gauge(name, f"{kind}s per state", ["state"])
                for state, n in sorted(counts.items()):
                    gauge.add_metric([state], float(n))
                per_state.append(gauge)
                waiting.add_metric([queue], float(n_waiting))
                leased.add_metric([queue], float(n_leased))
                fresh.add_metric([kind], float(n_fresh))
                stale.add_metric([kind], float(n_leased - n_fresh))
                if last is not None:
                    newest.add_metric([kind], max(0.0, (now - last).total_seconds()))
            studies = _gauge("hypodyn_studies", "studies per state", ["state"])
            study_counts = {s.value: 0 for s in StudyState}
            for state, n in session.execute(select(models.Study.state, func.count())
                                            .group_by(models.Study.state)):
                study_counts[state] = int(n)
            for state, n in sorted(study_counts.items()):
                studies.add_metric([state], float(n))
            outbox = _gauge("hypodyn_outbox_messages", "outbox rows no worker acknowledged yet, "
                            "per queue: pending (not sent) or dispatched (sent to the broker)",
                            ["queue", "status"])
            rows = {(route.queue, s): 0 for route in TASKS.values()
                    for s in ("pending", "dispatched")}
            sent = models.OutboxMessage.dispatched_at.is_not(None)
            for task, was_sent, n in session.execute(
                    select(models.OutboxMessage.task, sent, func.count()).where(
                        models.OutboxMessage.acked_at.is_(None)).group_by(
                        models.OutboxMessage.task, sent)):
                route = TASKS.get(task)
                if route is not None:
                    key = (route.queue, "dispatched" if was_sent else "pending")
                    rows[key] += int(n)
            for (queue, state), n in sorted(rows.items()):
                outbox.add_metric([queue, state], float(n))
        yield from (*per_state, studies, waiting, leased, fresh, stale, newest, outbox)

    def _broker(self, url: str) -> Iterator[Metric]:
        import redis

        up = _gauge("hypodyn_broker_up", "1 if the Redis broker answered this scrape, else 0")
        length = _gauge("hypodyn_broker_queue_length", "messages waiting in the broker's queue "
                        "(every priority level)", ["queue"])
        unacked = _gauge("hypodyn_broker_unacked_messages", "messages delivered to a worker "
                         "and not acknowledged yet (all queues)")
        queues = sorted({route.queue for route in TASKS.values()})
        try:
            if self._redis is None:
                self._redis = redis.Redis.from_url(url, socket_timeout=2.0,
                                                   socket_connect_timeout=2.0)
            pipe = self._redis.pipeline(transaction=False)
            for queue in queues:
                for name in (queue, *(f"{queue}{REDIS_PRIORITY_SEP}{level}"
                                      for level in REDIS_PRIORITY_LEVELS)):
                    pipe.llen(name)
            pipe.hlen("unacked")
            answers = [int(a) for a in pipe.execute()]
        except redis.RedisError as exc:
            log.warning("metrics: broker unreachable: %s", exc)
            up.add_metric([], 0.0)
            yield up
            return
        up.add_metric([], 1.0)
        per_queue = 1 + len(REDIS_PRIORITY_LEVELS)
        for i, queue in enumerate(queues):
            length.add_metric([queue], float(sum(answers[i * per_queue:(i + 1) * per_queue])))
        unacked.add_metric([], float(answers[-1]))
        yield from (up, length, unacked)


# --------------------------------------------------------------------------------------------
# The endpoint
# --------------------------------------------------------------------------------------------


def install_metrics(app: FastAPI, settings: Settings) -> None:
    """Time every request of ``app`` and serve ``GET /metrics`` (outside the OpenAPI
    document; open unless ``settings.metrics_token`` is set)."""
    shared = multiprocess_dir()
    registry = CollectorRegistry()
    # multiprocess mode: samples go to files in the directory, a scrape reads them all
    histogram = Histogram("hypodyn_http_request_duration_seconds",
                          "time from a request's arrival to its response's end, s",
                          ["method", "route", "status"], buckets=LATENCY_BUCKETS,
                          registry=None if shared else registry)
    if not shared:
        ProcessCollector(registry=registry)
        PlatformCollector(registry=registry)
    queue = QueueCollector(settings)
    registry.register(queue)
    token = settings.metrics_token.get_secret_value() if settings.metrics_token else None
    app.add_middleware(RequestMetrics, histogram=histogram)

    def scrape(request: Request) -> Response:
        if token is not None:
            given = request.headers.get("Authorization", "")
            if not hmac.compare_digest(given.encode(), f"Bearer {token}".encode()):
                return Response('{"detail":"missing or invalid metrics token"}',
                                status.HTTP_401_UNAUTHORIZED, media_type="application/json",
                                headers={"WWW-Authenticate": "Bearer"})
        if shared:
            scraped = CollectorRegistry()
            multiprocess.MultiProcessCollector(scraped, path=shared)  # type: ignore[no-untyped-call]
            scraped.register(queue)
            return Response(generate_latest(scraped), media_type=CONTENT_TYPE_LATEST)
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    app.add_api_route("/metrics", scrape, methods=["GET"], include_in_schema=False,
                      summary="Prometheus metrics")
