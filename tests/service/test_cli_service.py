"""The client commands against a real ``hypodyn serve`` (embedded, SQLite), run as a user runs
them, through pipes: ``submit --wait`` (the id first, progress on stderr, exit 1 when the study
is cancelled), ``studies list|show|cancel|resubmit|plot|kpis``, ``runs show``, unwrapped tables,
and ``study run`` on the same study file."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.procs import hypodyn_env
from tests.kit import ROOT
from tests.kit.servers import Server, embedded_server

pytestmark = pytest.mark.integration

EXAMPLE = ROOT / "docs" / "examples" / "study.json"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with embedded_server(tmp_path_factory.mktemp("cli-server")) as started:
        yield started


@pytest.fixture(scope="module")
def env(server: Server) -> dict[str, str]:
    """A project's client environment (its own project: the studies below are its only)."""
    token = server.tenant().token
    return hypodyn_env(HYPODYN_SERVER=server.url, HYPODYN_TOKEN=token,
                       PYTHONPATH=str(ROOT), COLUMNS="80")


def _hypodyn(args: list[str], env: dict[str, str], cwd: Path = ROOT, check: bool = True
             ) -> subprocess.CompletedProcess[str]:
    """``hypodyn ARGS`` as a subprocess, stdout and stderr piped (not terminals)."""
    done = subprocess.run([sys.executable, "-m", "service.cli.main", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=240, check=False)
    if check:
        assert done.returncode == 0, done.stdout + done.stderr
    return done


@pytest.fixture(scope="module")
def study(env: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> str:
    """docs/examples/study.json submitted with --wait from a folder that is not the
    repository's, as ``STUDY=$(hypodyn submit FILE --wait)`` would."""
    done = _hypodyn(["submit", str(EXAMPLE), "--wait"], env,
                    cwd=tmp_path_factory.mktemp("elsewhere"))
    study_id = done.stdout.strip()
    assert done.stdout == f"{uuid.UUID(study_id)}\n"  # stdout holds the id and nothing else
    assert "runs" in done.stderr and "2/2" in done.stderr and "10/10" in done.stderr
    return study_id


def test_submit_wait_prints_only_the_id_then_progress_on_stderr(study: str,
                                                               env: dict[str, str]) -> None:
    shown = json.loads(_hypodyn(["status", study, "--json"], env).stdout)
    assert shown["state"] == "completed" and shown["progress"]["points_done"] == 10


def test_studies_show_and_runs_show_tables_are_whole_lines_on_a_pipe(study: str,
                                                                    env: dict[str, str]
                                                                    ) -> None:
    shown = _hypodyn(["studies", "show", study], env)
    rows = [line for line in shown.stdout.splitlines() if "succeeded" in line]
    assert len(rows) == 2, shown.stdout  # one line per run, `succeeded` never split
    assert all(len(line) > 80 for line in rows)  # wider than rich's 80-column fallback
    assert "operating.pinion_torque" in shown.stdout and "succeede\n" not in shown.stdout
    assert shown.stderr.startswith(f"study {study} (quick start: two torques): completed, "
                                   "2/2 runs succeeded, 10/10 points; analysis nltv")
    detail = json.loads(_hypodyn(["studies", "show", study, "--json"], env).stdout)
    assert detail["study"]["id"] == study
    runs = sorted(detail["runs"], key=lambda r: r["index"])
    assert [r["parameters"] for r in runs] == [{"operating.pinion_torque": 150.0},
                                              {"operating.pinion_torque": 300.0}]
    run = _hypodyn(["runs", "show", runs[1]["id"]], env)
    assert run.stderr.startswith(f"run 1 of study {study} (operating.pinion_torque=300): "
                                 "succeeded, 5/5 points, 1 attempts")
    assert len([line for line in run.stdout.splitlines() if "periodic" in line]) == 5
    status = _hypodyn(["status", study], env)
    assert "succeeded" in status.stdout and "succeede\n" not in status.stdout


def test_studies_list_and_plots(study: str, env: dict[str, str], tmp_path: Path) -> None:
    listed = json.loads(_hypodyn(["studies", "list", "--json"], env).stdout)
    assert [s["id"] for s in listed] == [study]
    table = _hypodyn(["studies", "list"], env).stdout
    assert study in table and "quick start: two torques" in table and "completed" in table
    out = tmp_path / "overlay.png"
    plotted = _hypodyn(["studies", "plot", study, "--out", str(out), "--color-by",
                        "operating.pinion_torque"], env)
    assert out.read_bytes().startswith(b"\x89PNG") and f"wrote {out}" in plotted.stderr
    refused = _hypodyn(["studies", "plot", study, "--out", str(out), "--color-by", "backlash"],
                       env, check=False)
    assert refused.returncode == 2 and refused.stderr.strip() == (
        f"error: --color-by: 'backlash' is not a parameter of study {study} (its parameters: "
        "operating.pinion_torque; or 'run')")
    run_id = json.loads(_hypodyn(["studies", "show", study, "--json"], env).stdout)["runs"][0]["id"]
    png = tmp_path / "run.png"
    _hypodyn(["runs", "show", run_id, "--plot", str(png), "--json"], env)
    assert png.read_bytes().startswith(b"\x89PNG")


def test_studies_kpis_table_json_filters_and_files(study: str, env: dict[str, str],
                                                   tmp_path: Path) -> None:
    rows = json.loads(_hypodyn(["studies", "kpis", study, "--json"], env).stdout)
    assert [(r["index"], r["param.operating.pinion_torque"]) for r in rows] == [(0, 150.0),
                                                                                 (1, 300.0)]
    assert all(r["state"] == "succeeded" and r["max_dte_rms"] > 0 for r in rows)
    table = _hypodyn(["studies", "kpis", study], env).stdout
    assert len([line for line in table.splitlines() if "succeeded" in line]) == 2
    assert "max_dte_rms" in table and "min_safety_factor_bending" not in table
    worst = json.loads(_hypodyn(["studies", "kpis", study, "--sort", "max_pair_force",
                                 "--order", "desc", "--json"], env).stdout)
    assert [r["index"] for r in worst] == [1, 0]  # twice the torque, larger tooth forces
    picked = json.loads(_hypodyn(["studies", "kpis", study, "--filter",
                                  "param.operating.pinion_torque>200", "--json"], env).stdout)
    assert [r["index"] for r in picked] == [1]
    out = tmp_path / "kpis.csv"
    _hypodyn(["studies", "kpis", study, "--out", str(out)], env)
    lines = out.read_text().splitlines()
    assert lines[0].startswith('"run_id","index","state","reused_from",'
                               '"param.operating.pinion_torque","max_dte_rms"')
    assert len(lines) == 3
    parquet = tmp_path / "kpis.parquet"
    _hypodyn(["studies", "kpis", study, "--out", str(parquet)], env)
    assert parquet.read_bytes().startswith(b"PAR1")
    bad = _hypodyn(["studies", "kpis", study, "--filter", "max_dte_rms>abc"], env, check=False)
    assert bad.returncode == 2 and bad.stderr.strip() == (
        f"error: HTTP 422 (GET /api/v1/studies/{study}/kpis): query.filter: column 'max_dte_rms' "
        "needs a number, not 'abc'")


def test_resubmit_without_failed_runs_queues_none(study: str, env: dict[str, str]) -> None:
    done = _hypodyn(["studies", "resubmit", study], env)
    assert done.stdout == "0\n" and "0 failed runs queued again" in done.stderr


def test_submit_wait_exits_1_naming_each_failed_run_and_its_error(
        env: dict[str, str], tmp_path: Path) -> None:
    spec = json.loads(EXAMPLE.read_text())["spec"]
    # an offset the design's frames disagree with: accepted, then refused by the solver
    spec["space"] = {"kind": "list", "parameters": {"geometry.hypoid_offset": [0.023, 0.03]}}
    file = tmp_path / "failing.json"
    file.write_text(json.dumps({"design": str(ROOT / "solver/data/reference-design.json"),
                                "spec": spec}))
    done = _hypodyn(["submit", str(file), "--wait"], env, check=False)
    assert done.returncode == 1
    study_id = done.stdout.strip()
    assert done.stdout == f"{uuid.UUID(study_id)}\n"
    assert f"study {study_id} failed: 1 of 2 runs succeeded\n" in done.stderr
    assert ("  run 1 failed: chunk 0: SolverInputError: geometry.hypoid_offset = 0.03 m "
            "disagrees with the frames") in done.stderr
    again = _hypodyn(["studies", "resubmit", study_id], env)
    assert again.stdout == "1\n"


def test_submit_wait_exits_1_when_the_study_is_cancelled(study: str, env: dict[str, str],
                                                         tmp_path: Path) -> None:
    spec = json.loads(EXAMPLE.read_text())["spec"]
    spec["analysis"]["sweep"]["n"] = 400  # long enough to cancel while it runs
    spec["space"]["parameters"]["operating.pinion_torque"] = [100, 150, 200, 250, 300]
    file = tmp_path / "long.json"
    file.write_text(json.dumps({"design": str(ROOT / "solver/data/reference-design.json"),
                                "spec": spec}))
    proc = subprocess.Popen([sys.executable, "-m", "service.cli.main", "submit", str(file),
                             "--wait"], env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        started = time.monotonic()
        study_id = proc.stdout.readline().strip()  # printed before the wait, not after it
        assert uuid.UUID(study_id) and proc.poll() is None
        assert time.monotonic() - started < 30
        cancelled = _hypodyn(["studies", "cancel", study_id], env)
        assert cancelled.stdout in ("cancelling\n", "cancelled\n", "running\n")
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1
    assert f"study {study_id} cancelled: " in err
    assert json.loads(_hypodyn(["status", study_id, "--json"], env).stdout)["state"] == (
        "cancelled")


def test_study_run_takes_the_submit_file_from_any_folder(tmp_path: Path) -> None:
    env = hypodyn_env(PYTHONPATH=str(ROOT))
    done = _hypodyn(["study", "run", str(EXAMPLE)], env, cwd=tmp_path)
    rows = [line for line in done.stdout.splitlines() if "succeeded" in line]
    assert len(rows) == 2 and "2 runs, study completed" in done.stderr
    bare = tmp_path / "bare.json"  # the older form, a bare spec, still runs
    bare.write_text(json.dumps(json.loads(EXAMPLE.read_text())["spec"]))
    again = json.loads(_hypodyn(["study", "run", str(bare), "--json"], env, cwd=tmp_path).stdout)
    assert again["state"] == "completed" and len(again["runs"]) == 2
