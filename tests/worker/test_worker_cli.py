"""``hypodyn study run`` (embedded mode, in-process) and ``hypodyn worker``'s input checks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from service.cli.main import app
from tests.kit.studies import nltv_spec

pytestmark = pytest.mark.integration

runner = CliRunner()


def _study_file(tmp_path: Path, body: object) -> Path:
    path = tmp_path / "study.json"
    path.write_text(json.dumps(body), encoding="utf-8")
    return path


def test_study_run_computes_a_study_locally_and_prints_its_runs(tmp_path: Path) -> None:
    body = nltv_spec(n_runs=2, n=3)
    path = _study_file(tmp_path, body)
    result = runner.invoke(app, ["study", "run", str(path), "--data-dir", str(tmp_path / "d"),
                                 "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["state"] == "completed"
    assert [(r["run"], r["state"], r["points"]) for r in out["runs"]] == [
        (0, "succeeded", "3/3"), (1, "succeeded", "3/3")]
    assert out["runs"][1]["damping.mesh_ratio"] == pytest.approx(0.035)
    assert (tmp_path / "d" / "hypodyn.db").exists()
    table = runner.invoke(app, ["study", "run", str(path)])
    assert table.exit_code == 0 and "study worker-test: completed" in table.stdout


def test_study_run_rejects_a_bad_study_naming_the_field(tmp_path: Path) -> None:
    path = _study_file(tmp_path, {"mesh": {"kind": "builtin"}, "analysis": {"kind": "nltv"}})
    result = runner.invoke(app, ["study", "run", str(path)])
    assert result.exit_code == 2
    assert "analysis: sweep is required for kind 'nltv'" in result.stderr
    path = _study_file(tmp_path, {"mesh": {"kind": "builtin"}, "analysis": {"kind": "modes"},
                                  "space": {"parameters": {"backlash": [-1.0]}}})
    result = runner.invoke(app, ["study", "run", str(path)])
    assert result.exit_code == 2
    assert "space (run 0: backlash=-1): invalid design" in result.stderr


def test_worker_needs_a_broker_and_known_queues(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HYPODYN_BROKER_URL", raising=False)
    result = runner.invoke(app, ["worker"])
    assert result.exit_code == 2 and "HYPODYN_BROKER_URL is not set" in result.stderr
    monkeypatch.setenv("HYPODYN_BROKER_URL", "redis://127.0.0.1:6379/3")
    result = runner.invoke(app, ["worker", "--queues", "sweeps,bogus"])
    assert result.exit_code == 2
    assert "--queues: unknown queue(s) bogus; known: mesh, sweeps" in result.stderr
