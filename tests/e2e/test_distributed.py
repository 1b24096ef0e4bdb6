"""Distributed mode end to end: ``hypodyn serve`` and two ``hypodyn worker`` (Celery)
processes on Redis DB 5 and the PostgreSQL database hypodyn_e2e; everything goes over real
HTTP, and the work is done by the workers, not the server."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import redis

from tests.e2e.procs import REDIS_URL, Stack
from tests.e2e.scenario import run_scenario

pytestmark = pytest.mark.e2e

DRAIN_TIMEOUT_S = 15.0


def _drained(timeout: float) -> None:
    """Wait until the broker holds no queued or unacknowledged message."""
    client = redis.Redis.from_url(REDIS_URL, socket_connect_timeout=3)
    try:
        deadline = time.monotonic() + timeout
        while client.llen("sweeps") or client.llen("mesh") or client.hlen("unacked"):
            assert time.monotonic() < deadline, (
                f"broker not drained: sweeps {client.llen('sweeps')}, mesh "
                f"{client.llen('mesh')}, unacked {client.hlen('unacked')}")
            time.sleep(0.2)
    finally:
        client.close()


def test_scenario_in_distributed_mode(distributed: Stack, tmp_path: Path) -> None:
    """The same acceptance scenario as in embedded mode, with runs computed by two real Celery
    workers (each run stored exactly once, one attempt each), both of which took runs; the
    broker is left empty."""
    workers = [s for s in distributed.services.started if s.name.startswith("worker")]
    assert len(workers) == 2 and all(w.alive() for w in workers)
    report = run_scenario(distributed, tmp_path)
    # run.worker is "host:pid/thread" of the pool process that computed the run's last chunk
    pids = {int(r["worker"].split("/")[0].rsplit(":", 1)[1]) for r in report.runs}
    pools = [w.children() for w in workers]
    assert all(pool for pool in pools), pools
    assert pids <= pools[0] | pools[1], (pids, pools)  # computed by the workers only
    assert all(pids & pool for pool in pools), (pids, pools)  # and by both of them
    _drained(DRAIN_TIMEOUT_S)
    (server,) = [s for s in distributed.services.started if s.name == "serve"]
    serve_log = server.log_text()
    assert "run_chunk" not in serve_log, serve_log[-2000:]
    distributed.services.assert_clean_logs()
    print(f"\ndistributed: {len(report.snapshots)} progress polls, "
          + ", ".join(f"{k} {v:.1f}" for k, v in report.timings.items()))
