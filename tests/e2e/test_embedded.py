"""Embedded mode end to end: ``hypodyn serve`` alone (SQLite under HYPODYN_DATA_DIR, no
broker) runs studies in its in-process pool; everything goes over real HTTP."""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path

import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest

from tests.e2e.procs import ROOT, Stack, hypodyn
from tests.e2e.scenario import REQUIRED_PATHS, check_openapi, run_scenario

pytestmark = pytest.mark.e2e

#: The study file the README shows for ``hypodyn submit``.
STUDY_EXAMPLE = ROOT / "tests" / "e2e" / "data" / "study-example.json"
CLI_STUDY_TIMEOUT_S = 120.0


def test_openapi_is_served_with_study_and_results_paths(embedded: Stack) -> None:
    """GET /openapi.json answers without a token and documents the study and results
    endpoints (paths and methods), each authenticated with the project's bearer token."""
    doc = check_openapi(embedded.url)
    assert doc["info"]["title"] == "hypodyn"
    for path, methods in REQUIRED_PATHS.items():
        for method in methods:
            operation = doc["paths"][path][method]
            assert operation.get("summary"), (path, method)
            assert "401" in operation["responses"], (path, method)
    schemes = doc["components"]["securitySchemes"]
    assert any(s.get("scheme", "").lower() == "bearer" for s in schemes.values()), schemes
    assert "StudySpec" in doc["components"]["schemas"]


def test_scenario_in_embedded_mode(embedded: Stack, tmp_path: Path) -> None:
    """Design, LTCA upload, a 12-run NLTV grid study run by the server's own pool with
    monotonic progress, the result table (runs × points rows, plausible physics), a per-tooth
    force history and the Parquet exports: the whole acceptance scenario on SQLite."""
    report = run_scenario(embedded, tmp_path)
    (server,) = embedded.services.started
    # run.worker is "host:pid/thread": threads of the embedded pool in the server process
    for run in report.runs:
        process, thread = run["worker"].split("/")
        assert int(process.rsplit(":", 1)[1]) == server.pid, run["worker"]
        assert thread.startswith("hypodyn-job"), run["worker"]
    assert (embedded.tmp / "data" / "hypodyn.db").is_file()
    embedded.services.assert_clean_logs()
    print(f"\nembedded: {len(report.snapshots)} progress polls, "
          + ", ".join(f"{k} {v:.1f}" for k, v in report.timings.items()))


def _cli(stack: Stack, *args: str) -> str:
    """``hypodyn ARGS --server URL --token T`` from the repository root; its stdout."""
    return hypodyn([*args, "--server", stack.url, "--token", stack.token],
                   {**stack.env, "COLUMNS": "250"}).stdout


def test_cli_submit_status_results(embedded: Stack, tmp_path: Path) -> None:
    """The README's client commands as subprocesses: ``hypodyn submit`` of the example study
    file prints the study id, ``hypodyn status`` reports it (JSON and table) until it is
    completed, ``hypodyn results --out x.parquet`` writes every row with units metadata."""
    spec = json.loads(STUDY_EXAMPLE.read_text())["spec"]
    n_runs = 1
    for values in spec["space"]["parameters"].values():
        n_runs *= len(values)
    n_rows = n_runs * spec["analysis"]["sweep"]["n"]

    study_id = _cli(embedded, "submit", str(STUDY_EXAMPLE.relative_to(ROOT))).strip()
    assert str(uuid.UUID(study_id)) == study_id, study_id

    deadline = time.monotonic() + CLI_STUDY_TIMEOUT_S
    while True:
        study = json.loads(_cli(embedded, "status", study_id, "--json"))
        assert study["id"] == study_id and study["n_runs"] == n_runs, study
        if study["state"] in ("completed", "failed", "cancelled"):
            break
        assert time.monotonic() < deadline, f"still {study['state']}: {study['progress']}"
        time.sleep(0.5)
    assert study["state"] == "completed", study
    assert study["progress"]["succeeded"] == n_runs
    assert study["progress"]["points_done"] == n_rows

    table_text = _cli(embedded, "status", study_id)
    assert f"study {study_id}" in table_text and "completed" in table_text, table_text
    assert f"{n_rows}/{n_rows}" in table_text, table_text

    out = tmp_path / "x.parquet"
    written = hypodyn(["results", study_id, "--out", str(out), "--server", embedded.url,
                       "--token", embedded.token], embedded.env)
    assert f"wrote {out}" in written.stderr.replace("\n", ""), written.stderr
    table = pq.read_table(out)
    assert table.num_rows == n_rows
    meta = table.schema.metadata
    assert meta[b"hypodyn.study_id"].decode() == study_id
    assert json.loads(meta[b"hypodyn.units"])["dte_rms"] == "m"
    assert sorted(set(table.column("param.operating.pinion_torque").to_pylist())) == (
        spec["space"]["parameters"]["operating.pinion_torque"])
    assert all(v > 0 for v in table.column("dte_rms").to_pylist())
    embedded.services.assert_clean_logs()
