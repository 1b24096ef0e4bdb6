"""``deploy/slurm/hypodyn-workers.sbatch`` without Slurm: run with bash and the variables an
array task gets (``SLURM_ARRAY_JOB_ID``, ``SLURM_ARRAY_TASK_ID``, ``SLURM_CPUS_PER_TASK``)
against a real Redis (DB 7, flushed) and a SQLite database, it becomes (exec) a real Celery
worker named after the array task, which consumes a study's chunks; SIGTERM to the script's
process, as ``#SBATCH --signal=B:TERM@120`` sends it, shuts the worker down warm, exit 0,
leaving no process behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis

from service.db.migrations import upgrade_database
from service.settings import Settings
from tests.e2e.procs import ROOT, Service, Services, hypodyn_env, hypodyn_executable
from tests.kit.databases import runs_of
from tests.kit.studies import Submit, nltv_spec
from tests.kit.waits import assert_exactly_once, wait_for_study

pytestmark = pytest.mark.e2e

SCRIPT = ROOT / "deploy" / "slurm" / "hypodyn-workers.sbatch"
REDIS_URL = "redis://127.0.0.1:6379/7"
#: Bounded waits, s.
READY_TIMEOUT_S = 60.0
STUDY_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 30.0


@pytest.fixture()
def broker() -> Iterator[redis.Redis]:
    client = redis.Redis.from_url(REDIS_URL, socket_connect_timeout=3)
    try:
        client.ping()
    except redis.exceptions.ConnectionError as exc:
        pytest.fail(f"Redis not reachable at {REDIS_URL}: {exc}")
    client.flushdb()
    yield client
    client.flushdb()
    client.close()


def _start_script(services: Services, env: dict[str, str]) -> Service:
    """``bash hypodyn-workers.sbatch`` as a service (its own process group, a log file)."""
    log = services.log_dir / "slurm-task.log"
    argv = ["bash", str(SCRIPT)]
    with log.open("wb") as out:
        process = subprocess.Popen(argv, env=env, cwd=services.log_dir, stdout=out,
                                   stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                   start_new_session=True)
    service = Service("slurm-task", argv, process, log)
    services.started.append(service)
    return service


def test_an_array_task_runs_a_worker_that_consumes_and_stops_warm(
        tmp_path: Path, broker: redis.Redis, submit: Submit) -> None:
    settings = Settings(data_dir=tmp_path / "data", broker_url=REDIS_URL, database_url=None,
                        sweep_chunk_points=2)
    upgrade_database(settings)
    bin_dir = str(Path(hypodyn_executable()).parent)
    env = hypodyn_env(HYPODYN_BROKER_URL=REDIS_URL, HYPODYN_DATABASE_URL=settings.database,
                      HYPODYN_REAPER_INTERVAL_S="0.5", HYPODYN_SWEEP_CHUNK_POINTS="2",
                      SLURM_JOB_ID="4245", SLURM_ARRAY_JOB_ID="4242", SLURM_ARRAY_TASK_ID="3",
                      SLURM_CPUS_PER_TASK="1", NUMBA_CACHE_DIR=str(tmp_path / "numba"),
                      PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    with Services(tmp_path) as services:
        task = _start_script(services, env)
        services.wait_log(task, " ready.", READY_TIMEOUT_S)
        log = task.log_text()
        assert "hypodyn worker slurm-4242-3@%h on " in log and "queues sweeps, 1 processes" in log
        assert "slurm-4242-3@" in log  # Celery's node name, %h expanded
        # exec: the process Slurm signals is the worker itself, not a shell waiting for it
        cmdline = Path(f"/proc/{task.pid}/cmdline").read_bytes().split(b"\0")
        assert b"worker" in cmdline and b"bash" not in cmdline[0], cmdline
        ping = subprocess.run([sys.executable, "-m", "celery", "-b", REDIS_URL, "inspect",
                               "ping", "--timeout", "10"], capture_output=True, text=True,
                              timeout=60, check=False, cwd=ROOT)
        assert "slurm-4242-3@" in ping.stdout and "pong" in ping.stdout, ping.stdout + ping.stderr

        study_id = submit(settings, nltv_spec(n_runs=2, n=2, record_cycles=4))
        assert wait_for_study(settings, study_id, timeout=STUDY_TIMEOUT_S) == "completed"
        assert_exactly_once(settings, study_id, points_per_run=2)
        pool = task.children()
        assert {int(r.worker.split(":")[1].split("/")[0]) for r in runs_of(settings, study_id)
                } <= pool  # computed by the script's worker's pool

        os.kill(task.pid, signal.SIGTERM)  # what --signal=B:TERM sends: to the batch step only
        assert task.process.wait(timeout=STOP_TIMEOUT_S) == 0, task.tail()
        services.stop(task)  # nothing of its group may be left (pool children included)
        assert "Warm shutdown" in task.log_text() or "warm shutdown" in task.log_text()
        services.assert_clean_logs()
