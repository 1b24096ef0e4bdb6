"""End-to-end fixtures: the whole service as its users start it, over real HTTP.

* ``embedded``: ``hypodyn serve`` alone, SQLite under a temporary ``HYPODYN_DATA_DIR``, no
  broker; the server's in-process pool runs the studies.
* ``distributed``: ``hypodyn serve`` and two ``hypodyn worker`` (Celery) processes on Redis
  DB 5 (flushed first) and the PostgreSQL database ``hypodyn_e2e`` (dropped and created first).

Each fixture first creates a project and its token with ``hypodyn admin`` (subprocesses on the
same database), then starts the services on free ports, waits (bounded) until they are ready,
and stops every process of theirs at teardown (SIGTERM, then SIGKILL). A failed test prints the
tail of every running service's log.
"""

from __future__ import annotations

from collections.abc import Generator, Iterator

import psycopg
import pytest
import redis

from tests.e2e.procs import (
    PG_DATABASE,
    REDIS_URL,
    Services,
    Stack,
    create_tenant,
    hypodyn_env,
    serve,
)
from tests.kit.databases import PG_SERVER, recreate_pg_database

#: Bounded wait for a worker's "ready.", s.
WORKER_START_TIMEOUT_S = 60.0
#: Settings of every process of a stack: two-point chunks, so each run of the scenario is
#: computed in several chunks (and progress moves within a run, not only between runs).
COMMON_SETTINGS = {"HYPODYN_SWEEP_CHUNK_POINTS": "2"}

#: Services of the stacks now up (their logs are printed when a test fails).
_ACTIVE: list[Services] = []


@pytest.fixture(scope="module")
def embedded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    """``hypodyn serve`` in embedded mode: HYPODYN_DATA_DIR only (SQLite), no broker."""
    tmp = tmp_path_factory.mktemp("embedded")
    env = hypodyn_env(HYPODYN_DATA_DIR=str(tmp / "data"), HYPODYN_EMBEDDED_WORKERS="2",
                      **COMMON_SETTINGS)
    token = create_tenant(env, "e2e-embedded")
    with Services(tmp) as services:
        _ACTIVE.append(services)
        try:
            url = serve(services, "serve", env, tmp)
            yield Stack(url, token, "embedded", "sqlite", env, services, tmp)
        finally:
            _ACTIVE.remove(services)


def _require_backends() -> redis.Redis:
    """The Redis client of DB 5; the test fails (never skips) when a backend is down."""
    try:
        with psycopg.connect(f"{PG_SERVER}/postgres", connect_timeout=3):
            pass
    except psycopg.OperationalError as exc:
        pytest.fail(f"PostgreSQL not reachable at {PG_SERVER} (start it, e.g. with .ci/run): "
                    f"{exc}")
    client = redis.Redis.from_url(REDIS_URL, socket_connect_timeout=3)
    try:
        client.ping()
    except redis.exceptions.ConnectionError as exc:
        pytest.fail(f"Redis not reachable at {REDIS_URL} (start it, e.g. with .ci/run): {exc}")
    return client


@pytest.fixture(scope="module")
def distributed(tmp_path_factory: pytest.TempPathFactory) -> Generator[Stack, None, None]:
    """``hypodyn serve`` and two ``hypodyn worker`` processes (one pool process each) on
    Redis DB 5 and PostgreSQL database hypodyn_e2e, both emptied first."""
    broker = _require_backends()
    broker.flushdb()
    database_url = recreate_pg_database(PG_DATABASE)
    tmp = tmp_path_factory.mktemp("distributed")
    env = hypodyn_env(HYPODYN_DATABASE_URL=database_url, HYPODYN_BROKER_URL=REDIS_URL,
                      HYPODYN_DATA_DIR=str(tmp / "data"), **COMMON_SETTINGS)
    token = create_tenant(env, "e2e-distributed")
    try:
        with Services(tmp) as services:
            _ACTIVE.append(services)
            try:
                workers = [services.start(f"worker{i}", [
                    "worker", "--queues", "mesh,sweeps", "--concurrency", "1",
                    "--loglevel", "INFO"], env, cwd=tmp) for i in (1, 2)]
                url = serve(services, "serve", env, tmp)
                for worker in workers:
                    services.wait_log(worker, " ready.", WORKER_START_TIMEOUT_S)
                yield Stack(url, token, "distributed", "postgresql", env, services, tmp)
            finally:
                _ACTIVE.remove(services)
    finally:
        broker.flushdb()
        broker.close()


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]
                              ) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    """Keep each phase's report on the item, for :func:`_logs_on_failure`."""
    report = yield
    setattr(item, f"e2e_report_{report.when}", report)
    return report


@pytest.fixture(autouse=True)
def _logs_on_failure(request: pytest.FixtureRequest) -> Iterator[None]:
    """Print the tail of every running service's log after a failed test."""
    yield
    report: pytest.TestReport | None = getattr(request.node, "e2e_report_call", None)
    if report is not None and report.failed:
        for services in _ACTIVE:
            print(services.logs())
