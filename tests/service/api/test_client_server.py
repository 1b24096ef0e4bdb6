"""End to end: ``hypodyn admin`` creates a project and a token, ``hypodyn serve`` runs in a
subprocess (uvicorn, embedded worker pool, SQLite), and the Python client and the
``submit``/``status``/``results`` commands drive real studies through it."""

from __future__ import annotations

import io
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest
from typer.testing import CliRunner

from service.cli.main import app as cli
from service.client import HypodynClient, HypodynError
from tests.kit import ROOT
from tests.kit.factories import design_body, ltca_csv

pytestmark = pytest.mark.integration

STARTUP_TIMEOUT_S = 60.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture()
def server(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[str, str]]:
    """(URL, token) of a fresh embedded-mode server on SQLite under ``tmp_path``."""
    for name in [k for k in os.environ if k.startswith("HYPODYN_")]:
        monkeypatch.delenv(name)
    monkeypatch.setenv("HYPODYN_DATA_DIR", str(tmp_path / "data"))
    runner = CliRunner()
    created = runner.invoke(cli, ["admin", "create-project", "demo"])
    assert created.exit_code == 0, created.output
    again = runner.invoke(cli, ["admin", "create-project", "demo"])
    assert again.exit_code == 2 and "exists already" in again.output
    token = runner.invoke(cli, ["admin", "create-token", "demo"]).stdout.strip().splitlines()[0]
    assert len(token) == 43
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    log = (tmp_path / "serve.log").open("w")
    proc = subprocess.Popen([sys.executable, "-m", "service.cli.main", "serve", "--port",
                             str(port), "--log-level", "warning"],
                            cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    try:
        while True:
            try:
                if httpx.get(url + "/health", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert proc.poll() is None, (tmp_path / "serve.log").read_text()
            assert time.monotonic() < deadline, "server did not start"
            time.sleep(0.2)
        yield url, token
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        log.close()


def test_client_and_cli_against_a_running_server(server: tuple[str, str], tmp_path: Path
                                                 ) -> None:
    url, token = server
    with HypodynClient(url, token) as hd:
        assert hd.health()["mode"] == "embedded"
        design = hd.create_design(design_body())
        assert hd.create_design(design_body())["id"] == design["id"]
        dataset = hd.upload_ltca(design["id"], ltca_csv(), source_tool="builtin")
        assert len(hd.mesh(dataset["id"])["interfaces"]) == len(dataset["summary"]["pairs"])
        with pytest.raises(HypodynError) as err:
            hd.design("00000000-0000-0000-0000-000000000000")
        assert err.value.status_code == 404 and err.value.detail == "design not found"

        spec = {"name": "lti", "mesh": {"kind": "ltca", "ltca_dataset_id": dataset["id"]},
                "analysis": {"kind": "lti", "sweep": {"start_hz": 500, "stop_hz": 3000,
                                                      "n": 6}},
                "space": {"kind": "list", "parameters": {"backlash": [1e-4, 2e-4]}}}
        study = hd.submit_study(design["id"], spec, idempotency_key="lti-1")
        replay = hd.submit_study(design["id"], spec, idempotency_key="lti-1")
        assert replay["id"] == study["id"]
        done = hd.wait(study["id"], timeout=120, poll=0.2)
        assert done["state"] == "completed", hd.runs(study["id"])
        assert done["progress"]["succeeded"] == 2 and done["progress"]["points_done"] == 12
        rows = hd.results(study["id"], ["mesh_frequency_hz>=2000"])
        assert len(rows) == 2 * 3 and {r["run_index"] for r in rows} == {0, 1}  # 2, 2.5, 3 kHz
        table = pq.read_table(io.BytesIO(hd.export(study["id"])))
        assert table.num_rows == 12 and "param.backlash" in table.column_names

        nltv = hd.submit_study(design["id"], {
            "mesh": {"kind": "ltca", "ltca_dataset_id": dataset["id"]},
            "analysis": {"kind": "nltv", "record_cycles": 4,
                         "sweep": {"start_hz": 1000, "stop_hz": 2000, "n": 2}}})
        assert hd.wait(nltv["id"], timeout=180, poll=0.2)["state"] == "completed"
        run = hd.runs(nltv["id"])[0]
        index = hd.tooth_histories(run["id"])
        assert index, "an NLTV run with a multi-point mesh stores tooth histories"
        first = index[0]
        history = hd.tooth_history(run["id"], point=first["point_index"], pair=first["pair"],
                                   direction=first["direction"])
        assert len(history["force"]) == first["n_samples"] > 10
        assert max(history["force"]) > 0
        out = tmp_path / "histories.parquet"
        hd.export_tooth_histories(nltv["id"], out)
        assert pq.read_table(out).num_rows == sum(h["n_samples"] for h in index)

    runner = CliRunner(env={"HYPODYN_SERVER": url, "HYPODYN_TOKEN": token})
    (tmp_path / "design.json").write_text(json.dumps(design_body()))
    (tmp_path / "case.csv").write_text(ltca_csv())
    (tmp_path / "study.json").write_text(json.dumps({
        "design": "design.json", "ltca": "case.csv",
        "spec": {"mesh": {"kind": "ltca"}, "analysis": {
            "kind": "lti", "sweep": {"start_hz": 500, "stop_hz": 1500, "n": 3}}}}))
    submitted = runner.invoke(cli, ["submit", str(tmp_path / "study.json"), "--wait", "--json"])
    assert submitted.exit_code == 0, submitted.output
    study_id = json.loads(submitted.stdout)["id"]
    status = runner.invoke(cli, ["status", study_id, "--json"])
    assert json.loads(status.stdout)["state"] == "completed"
    assert "completed" in runner.invoke(cli, ["status", study_id]).stdout
    out = tmp_path / "big.parquet"
    filtered = runner.invoke(cli, ["results", study_id, "--filter", "mesh_frequency_hz>600",
                                   "--out", str(out)])
    assert filtered.exit_code == 0, filtered.output
    table = pq.read_table(out)
    assert table.num_rows == 2
    assert json.loads(table.schema.metadata[b"hypodyn.filters"]) == ["mesh_frequency_hz>600"]
    assert runner.invoke(cli, ["results", study_id, "--out", str(tmp_path / "all.csv")]
                         ).exit_code == 0
    assert (tmp_path / "all.csv").read_text().count("\n") == 1 + 3
    shown = runner.invoke(cli, ["results", study_id, "--filter", "bogus>1"])
    assert shown.exit_code == 2 and "unknown column 'bogus'" in shown.output
    denied = CliRunner(env={"HYPODYN_SERVER": url, "HYPODYN_TOKEN": "wrong"}).invoke(
        cli, ["status", study_id])
    assert denied.exit_code == 2 and "missing or invalid bearer token" in denied.output


def _readme_block(name: str) -> str:
    """The fenced code block after ``<!-- durability-pipeline:NAME -->`` in README.md."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    after = text.split(f"<!-- durability-pipeline:{name} -->", 1)[1]
    return after.split("```", 2)[1].split("\n", 1)[1]


def _checkout_view(path: Path) -> Path:
    """A folder where the README's relative paths (docs/, solver/) resolve, outputs land."""
    path.mkdir()
    for name in ("docs", "solver"):
        (path / name).symlink_to(ROOT / name)
    return path


def test_readme_durability_pipeline_runs_as_written(server: tuple[str, str], tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    url, token = server
    lines = _readme_block("bash").splitlines()
    assert lines[0].startswith("export HYPODYN_SERVER=")  # the placeholders: set below
    shell = _checkout_view(tmp_path / "shell")
    env = {**os.environ, "HYPODYN_SERVER": url, "HYPODYN_TOKEN": token, "PYTHONPATH": str(ROOT),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", "\n".join(lines[1:])], cwd=shell,
                          env=env, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    page = json.loads(done.stdout[done.stdout.rindex('{"data"'):])
    assert page["count"] == 22 and {r["mode"] for r in page["data"]} == {"bending", "contact"}
    assert all(r["damage_per_block"] > 0 and r["block_duration_s"] == 3600
               for r in page["data"])
    csv_text = (shell / "damage.csv").read_text()
    assert csv_text.startswith("# hypodyn.version: ") and "# hypodyn.units: " in csv_text
    table = pq.read_table(shell / "damage.parquet")
    assert table.num_rows == 2 * 208 and b"hypodyn.provenance" in table.schema.metadata
    assert (shell / "kv-map.png").read_bytes().startswith(b"\x89PNG")
    auth = {"Authorization": f"Bearer {token}"}
    (study,) = httpx.get(f"{url}/api/v1/studies", headers=auth).json()["data"]
    analyses = httpx.get(f"{url}/api/v1/studies/{study['id']}/durability", headers=auth).json()
    assert analyses["count"] == 1  # durability-remote and curl asked the same: one analysis

    client_dir = _checkout_view(tmp_path / "client")
    monkeypatch.chdir(client_dir)
    monkeypatch.setenv("HYPODYN_SERVER", url)
    monkeypatch.setenv("HYPODYN_TOKEN", token)
    scope: dict[str, object] = {}
    exec(compile(_readme_block("python"), "README.md", "exec"), scope)
    kv = scope["kv"]
    assert isinstance(kv, dict) and kv["pinion_torque"] == [200.0, 400.0]
    assert len(kv["dynamic_factor"]) == 2 and len(kv["dynamic_factor"][0]) == 2
    assert pq.read_table(client_dir / "damage.parquet").num_rows == 2 * 208
