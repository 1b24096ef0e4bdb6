"""Real Celery: two ``celery -A worker.celery_app worker`` processes on Redis (DB 3) and the
PostgreSQL test database. A study submitted through the outbox completes, and so does a
durability analysis of it on the mesh queue; SIGKILL of a whole
worker, or of one prefork pool child, in the middle of a sweep still leaves every point
stored exactly once with bounded attempts. No eager mode, no mocks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import redis

from service.db import models
from service.db.session import session_factory, write_session
from service.durability.request import DurabilityRequest
from service.durability.targets import submit_durability
from service.outbox import dispatch_pending
from service.settings import Settings
from tests.kit import ROOT
from tests.kit.databases import count, runs_of
from tests.kit.studies import Submit, nltv_spec, torque_study_spec
from tests.kit.waits import assert_exactly_once, wait_for_study
from worker.celery_app import celery_config, make_celery, time_limits

pytestmark = pytest.mark.integration

REDIS_URL = "redis://127.0.0.1:6379/3"
#: Test timings: heartbeat and visibility timeout short enough to watch recovery happen.
WORKER_ENV = {"HYPODYN_SWEEP_CHUNK_POINTS": "2", "HYPODYN_HEARTBEAT_TIMEOUT_S": "2",
              "HYPODYN_REAPER_INTERVAL_S": "0.5", "HYPODYN_VISIBILITY_TIMEOUT_S": "8",
              "HYPODYN_MAX_ATTEMPTS": "3"}
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 10.0


def test_configuration_follows_the_reliability_checklist() -> None:
    settings = Settings(broker_url=REDIS_URL, visibility_timeout_s=600)
    conf = celery_config(settings)
    assert conf["task_acks_late"] and conf["task_reject_on_worker_lost"]
    assert conf["worker_prefetch_multiplier"] == 1 and conf["worker_disable_prefetch"]
    assert conf["worker_cancel_long_running_tasks_on_connection_loss"]
    assert conf["task_ignore_result"] and conf["accept_content"] == ["json"]
    assert conf["broker_connection_retry_on_startup"]
    assert conf["worker_send_task_events"] and conf["task_send_sent_event"]  # Flower sees tasks
    assert conf["worker_max_memory_per_child"] > 0
    for where in (conf["broker_transport_options"], conf["result_backend_transport_options"]):
        assert where["visibility_timeout"] == 600
    assert conf["visibility_timeout"] == 600
    # the time limits no longer derive from the visibility timeout (a copy of a long chunk
    # is skipped at its claim): the soft limit is the setting, the hard one 60 s later
    assert (conf["task_soft_time_limit"], conf["task_time_limit"]) == (3000.0, 3060.0)
    assert time_limits(settings.model_copy(update={"chunk_time_limit_s": 8.0})) == (8.0, 68.0)
    assert conf["task_routes"] == {"hypodyn.durability": {"queue": "mesh"},
                                   "hypodyn.run_chunk": {"queue": "sweeps"}}
    app = make_celery(settings, set_as_current=False)
    assert {(q.name, q.exchange.name, q.routing_key) for q in app.conf.task_queues} == {
        ("mesh", "mesh", "mesh"), ("sweeps", "sweeps", "sweeps")}


def _redis() -> redis.Redis:
    client = redis.Redis.from_url(REDIS_URL, socket_connect_timeout=2)
    try:
        client.ping()
    except redis.exceptions.ConnectionError:
        pytest.fail(f"Redis not reachable at {REDIS_URL}")
    return client


@dataclass
class Worker:
    name: str
    process: subprocess.Popen[bytes]
    log: Path

    @property
    def pid(self) -> int:
        return self.process.pid

    def children(self) -> list[int]:
        path = Path(f"/proc/{self.pid}/task/{self.pid}/children")
        return [int(p) for p in path.read_text().split()] if path.exists() else []

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


def _start(name: str, tmp: Path, settings: Settings) -> Worker:
    env = {**os.environ, **WORKER_ENV, "HYPODYN_BROKER_URL": REDIS_URL,
           "HYPODYN_DATABASE_URL": settings.database, "HYPODYN_DATA_DIR": str(tmp)}
    log = tmp / f"{name}.log"
    with log.open("wb") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "celery", "-A", "worker.celery_app", "worker",
             "-Q", "sweeps,mesh", "-c", "1", "-n", f"{name}@%h", "--loglevel=INFO",
             "--without-gossip", "--without-mingle", "--without-heartbeat"],
            cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT,
            start_new_session=True)  # its own process group: the worker and its pool
    return Worker(name, process, log)


def _stop(worker: Worker) -> None:
    """Warm shutdown, SIGKILL of the whole group after STOP_TIMEOUT_S."""
    try:
        os.killpg(worker.pid, signal.SIGTERM)
        worker.process.wait(timeout=STOP_TIMEOUT_S)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        pass
    try:
        os.killpg(worker.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    worker.process.wait(timeout=STOP_TIMEOUT_S)


@pytest.fixture()
def workers(pg_db: Settings, tmp_path: Path) -> Iterator[tuple[Settings, list[Worker]]]:
    """Two running workers, and Settings to submit with (distributed mode)."""
    _redis().flushdb()
    settings = pg_db.model_copy(update={"broker_url": REDIS_URL, "visibility_timeout_s": 8,
                                        "heartbeat_timeout_s": 2.0, "max_attempts": 3})
    started = [_start(f"w{i}", tmp_path, settings) for i in (1, 2)]
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        for w in started:
            while "ready." not in w.log_text():
                assert w.process.poll() is None, w.log_text()[-3000:]
                assert time.monotonic() < deadline, w.log_text()[-3000:]
                time.sleep(0.1)
        yield settings, started
    finally:
        for w in started:
            _stop(w)
        assert all(w.process.poll() is not None for w in started)
        _redis().flushdb()


def _leased(settings: Settings, study_id: uuid.UUID) -> dict[int, tuple[uuid.UUID, int]]:
    """pid of the lease holder → (run, chunk), for the chunks being computed."""
    out = {}
    for run in runs_of(settings, study_id):
        if run.state == "running" and run.lease:
            pid = int(run.worker.split(":")[1].split("/")[0])
            out[pid] = (run.id, run.chunks_done)
    return out


def _wait_for_lease(settings: Settings, study_id: uuid.UUID, pids: set[int],
                    min_chunk: int = 2) -> tuple[int, uuid.UUID]:
    """(pid, run) of a chunk ≥ ``min_chunk`` in flight in one of ``pids``: mid-sweep."""
    deadline = time.monotonic() + 30
    while True:
        held = {pid: run for pid, (run, chunk) in _leased(settings, study_id).items()
                if pid in pids and chunk >= min_chunk}
        if held:
            pid = sorted(held)[0]
            return pid, held[pid]
        assert time.monotonic() < deadline, "no chunk in flight"
        time.sleep(0.005)


def _assert_attempts_bounded(settings: Settings, study_id: uuid.UUID) -> list[int]:
    attempts = [r.attempts for r in runs_of(settings, study_id)]
    assert all(1 <= a <= settings.max_attempts for a in attempts), attempts
    return attempts


def _drained(client: redis.Redis, timeout: float) -> None:
    """Wait until no message is unacked or queued (a restored one was consumed and acked)."""
    deadline = time.monotonic() + timeout
    while client.hlen("unacked") or client.llen("sweeps"):
        assert time.monotonic() < deadline, "messages left in Redis"
        time.sleep(0.2)


def test_study_completes_on_two_real_workers(workers: tuple[Settings, list[Worker]],
                                             submit: Submit) -> None:
    settings, _ = workers
    t0 = time.monotonic()
    study_id = submit(settings, nltv_spec(n_runs=8, n=4))
    assert wait_for_study(settings, study_id, timeout=60) == "completed"
    print(f"\n8 runs x 4 points on 2 workers: {time.monotonic() - t0:.1f} s")
    assert_exactly_once(settings, study_id, points_per_run=4)
    assert _assert_attempts_bounded(settings, study_id) == [1] * 8
    hosts = {r.worker.split("/")[0] for r in runs_of(settings, study_id)}
    assert len(hosts) == 2, hosts  # both workers took runs
    _drained(_redis(), timeout=5)


def test_durability_is_computed_by_a_real_worker(workers: tuple[Settings, list[Worker]],
                                                submit: Submit) -> None:
    settings, started = workers
    study_id = submit(settings, torque_study_spec())
    assert wait_for_study(settings, study_id, timeout=60) == "completed"
    with write_session(settings) as session:
        analysis = submit_durability(session, study=session.get_one(models.Study, study_id),
                                     run=None, request=DurabilityRequest())
        analysis_id = analysis.id
    dispatch_pending(settings)  # to the mesh queue (or a worker's reaper sends it first)
    deadline = time.monotonic() + 60
    while True:
        with session_factory(settings)() as session:
            row = session.get_one(models.DurabilityAnalysis, analysis_id)
        if row.state in ("succeeded", "failed"):
            break
        assert time.monotonic() < deadline, row.state
        time.sleep(0.1)
    assert (row.state, row.attempts, row.error) == ("succeeded", 1, "")
    pid = int(row.worker.split(":")[1].split("/")[0])
    assert pid in {c for w in started for c in w.children()}  # a pool child computed it
    assert count(settings, models.DurabilityDamage, analysis_id=analysis_id) == 2 * 208
    _drained(_redis(), timeout=5)


def test_sigkill_of_a_whole_worker_mid_sweep(workers: tuple[Settings, list[Worker]],
                                             submit: Submit) -> None:
    settings, (w1, w2) = workers
    study_id = submit(settings, nltv_spec(n_runs=8, n=16))
    pid, run_id = _wait_for_lease(settings, study_id, set(w1.children()))
    before = {r.id: r.chunks_done for r in runs_of(settings, study_id)}
    t_kill = time.monotonic()
    os.kill(w1.pid, signal.SIGKILL)  # the worker, and with it (as in a container) its pool
    os.kill(pid, signal.SIGKILL)
    w1.process.wait(timeout=STOP_TIMEOUT_S)
    assert 2 <= before[run_id] < 8  # mid-sweep: 8 chunks per run
    assert wait_for_study(settings, study_id, timeout=90) == "completed"
    recovery = time.monotonic() - t_kill
    assert_exactly_once(settings, study_id, points_per_run=16)
    attempts = _assert_attempts_bounded(settings, study_id)
    (killed,) = [r for r in runs_of(settings, study_id) if r.id == run_id]
    assert killed.attempts == 2  # requeued once by the reaper of the surviving worker
    assert f"run {run_id}: worker " in w2.log_text() and "requeued, attempt 2" in w2.log_text()
    print(f"\nwhole-worker SIGKILL: completed {recovery:.1f} s after the kill, "
          f"attempts {attempts}")
    # the killed worker's unacked message comes back after the visibility timeout, and is
    # skipped as done or stale: still exactly once
    _drained(_redis(), timeout=30)
    assert_exactly_once(settings, study_id, points_per_run=16)
    assert "skipped:" in w2.log_text()


def test_sigkill_of_a_prefork_child_mid_sweep(workers: tuple[Settings, list[Worker]],
                                              submit: Submit) -> None:
    settings, (w1, w2) = workers
    study_id = submit(settings, nltv_spec(n_runs=8, n=16))
    children = set(w1.children()) | set(w2.children())
    pid, run_id = _wait_for_lease(settings, study_id, children)
    t_kill = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    assert wait_for_study(settings, study_id, timeout=90) == "completed"
    recovery = time.monotonic() - t_kill
    assert_exactly_once(settings, study_id, points_per_run=16)
    attempts = _assert_attempts_bounded(settings, study_id)
    (killed,) = [r for r in runs_of(settings, study_id) if r.id == run_id]
    assert killed.attempts == 2  # redelivered (reject_on_worker_lost), detected by the lease
    assert all(w.process.poll() is None for w in (w1, w2))  # the pools replaced the child
    print(f"\nprefork child SIGKILL: completed {recovery:.1f} s after the kill, "
          f"attempts {attempts}")
    _drained(_redis(), timeout=10)


def test_a_chunk_that_keeps_killing_its_worker_ends_failed_resource(
        workers: tuple[Settings, list[Worker]], submit: Submit) -> None:
    """The message loop of reject_on_worker_lost (an OOM-killed chunk comes back forever) is
    cut by the attempt cap in our database."""
    settings, started = workers
    body = nltv_spec(n_runs=1, n=40)
    body["space"] = {}
    study_id = submit(settings, body)
    (run,) = runs_of(settings, study_id)
    killed: list[str] = []
    deadline = time.monotonic() + 60
    while len(killed) < settings.max_attempts:
        assert time.monotonic() < deadline, killed
        (current,) = runs_of(settings, study_id)
        if current.lease and current.lease not in killed:
            pid = int(current.worker.split(":")[1].split("/")[0])
            if any(pid in w.children() for w in started):
                os.kill(pid, signal.SIGKILL)
                killed.append(current.lease)
        time.sleep(0.005)
    assert wait_for_study(settings, study_id, timeout=30) == "failed"
    (run,) = runs_of(settings, study_id)
    assert (run.state, run.attempts) == ("failed_resource", settings.max_attempts)
    assert "max_attempts=3 (killed or out of memory?)" in run.error
    assert count(settings, models.RunPoint, run_id=run.id) == run.points_done < run.points_total
    assert all(w.process.poll() is None for w in started)
    _drained(_redis(), timeout=10)
