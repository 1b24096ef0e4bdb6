"""Distributed mode end to end: ``hypodyn serve`` and two ``hypodyn worker`` (Celery)
processes on Redis DB 5 and the PostgreSQL database hypodyn_e2e; everything goes over real
HTTP, and the work is done by the workers, not the server."""

from __future__ import annotations

import time
from pathlib import Path

import redis

from tests.e2e.conftest import REDIS_URL
from tests.e2e.procs import Stack
from tests.e2e.scenario import run_scenario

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
    report = run_scenario(distributed, tmp_path)
    processes = {r["worker"].split("/")[0] for r in report.runs}
    assert len(processes) == 2, processes  # host:pid of the two workers' pool processes
    assert not any("hypodyn-job" in r["worker"] for r in report.runs)  # no embedded pool
    _drained(DRAIN_TIMEOUT_S)
    serve_log = distributed.services.started[-1].log_text()
    assert "run_chunk" not in serve_log, serve_log[-2000:]
    print(f"\ndistributed: {len(report.snapshots)} progress polls, "
          + ", ".join(f"{k} {v:.1f}" for k, v in report.timings.items()))
