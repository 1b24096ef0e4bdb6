"""``hypodyn serve`` in embedded mode stopped with SIGTERM (``docker stop``, systemd,
Kubernetes) while a chunk is being computed: the server stops its pool gracefully, letting the
running chunk finish (``stop_embedded_pool``), so that after a restart on the same data folder
the study completes without any run counted as a lost worker."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from service.client import HypodynClient
from tests.e2e.procs import Services, create_tenant, hypodyn_env, serve
from tests.e2e.scenario import REFERENCE_DESIGN

pytestmark = pytest.mark.e2e

#: One chunk per run, long enough (a few seconds) to be caught in flight.
POINTS = 16
SPEC: dict[str, Any] = {
    "name": "e2e sigterm",
    "mesh": {"kind": "builtin"},
    "analysis": {"kind": "nltv", "record_cycles": 8,
                 "sweep": {"start_hz": 800.0, "stop_hz": 2400.0, "n": POINTS}},
    "space": {"kind": "list", "parameters": {"operating.pinion_torque": [250.0, 350.0]}},
}
IN_FLIGHT_TIMEOUT_S = 60.0
STUDY_TIMEOUT_S = 120.0


def test_sigterm_lets_running_chunks_finish(tmp_path: Path) -> None:
    """SIGTERM mid-chunk, restart: every run succeeds at its first attempt, each point once."""
    env = hypodyn_env(HYPODYN_DATA_DIR=str(tmp_path / "data"), HYPODYN_EMBEDDED_WORKERS="2",
                      HYPODYN_SWEEP_CHUNK_POINTS=str(POINTS))
    token = create_tenant(env, "e2e-sigterm")
    with Services(tmp_path) as services:
        url = serve(services, "serve1", env, tmp_path)
        with HypodynClient(url, token) as hd:
            design = hd.create_design(REFERENCE_DESIGN)
            study_id = hd.submit_study(design["id"], SPEC)["id"]
            services.wait("a chunk in flight", lambda: True if any(
                r["state"] == "running" for r in hd.runs(study_id)) else None,
                IN_FLIGHT_TIMEOUT_S, poll=0.05)
        (first,) = services.started
        services.stop(first)  # SIGTERM to the server; SIGKILL only if it hangs

        url = serve(services, "serve2", env, tmp_path)
        with HypodynClient(url, token) as hd:
            study = hd.wait(study_id, timeout=STUDY_TIMEOUT_S, poll=0.2)
            runs = hd.runs(study_id)
            rows = hd.results(study_id)
        assert study["state"] == "completed", (study, runs)
        assert len(rows) == len({(r["run_index"], r["point_index"]) for r in rows}) == (
            len(runs) * POINTS)
        # a chunk cut off by the SIGTERM would have left its lease behind: the restarted
        # pool then counts a lost worker and starts attempt 2
        assert [r["attempts"] for r in runs] == [1] * len(runs), [
            (r["index"], r["attempts"], r["error"]) for r in runs]
        services.assert_clean_logs()
