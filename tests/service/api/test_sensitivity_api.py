"""Sensitivity indices through the API on real parts, on SQLite and PostgreSQL: a Saltelli
study over two design parameters (constant mesh, a 2-point LTI sweep) runs on the embedded
pool; ``/sensitivity`` equals SALib's own analysis of the exported KPI table, the bar plot is a
PNG, and a grid study (409), an unknown KPI (422) and an unfinished study (409) are refused.
A Morris study through the command line over real HTTP: ``hypodyn sensitivity`` and
``hypodyn export --optuna``, read back with optuna."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from SALib.analyze import sobol
from typer.testing import CliRunner

from service.cli.main import app as cli
from service.sensitivity import CONF_LEVEL, NUM_RESAMPLES
from tests.kit.api import Api, serving
from tests.kit.factories import design_body
from tests.kit.waits import wait_for_state
from tests.service.web.test_web_pages import _sign_in

pytestmark = pytest.mark.integration

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PARAMETERS = {"operating.pinion_torque": {"low": 100.0, "high": 400.0},
              "damping.mesh_ratio": {"low": 0.02, "high": 0.08}}
LTI = {"kind": "lti", "sweep": {"start_hz": 800.0, "stop_hz": 2400.0, "n": 2}}
SALTELLI: dict[str, Any] = {
    "name": "saltelli", "mesh": {"kind": "constant"}, "analysis": LTI,
    "space": {"kind": "saltelli", "n": 4, "seed": 7, "parameters": PARAMETERS}}
TIMEOUT_S = 60.0



def _submit(api: Api, spec: dict[str, Any]) -> str:
    design = api.a.post("/designs", json=design_body()).json()
    created = api.a.post("/studies", json={"design_id": design["id"], "spec": spec})
    assert created.status_code == 201, created.json()
    study_id: str = created.json()["id"]
    return study_id


def _finished(api: Api, spec: dict[str, Any]) -> str:
    study_id = _submit(api, spec)
    study = wait_for_state(api.a, f"/studies/{study_id}", ("completed", "failed", "cancelled"),
                           TIMEOUT_S)
    assert study["state"] == "completed", api.a.get(f"/studies/{study_id}/runs").json()
    return study_id


def test_saltelli_indices_equal_salib_on_the_exported_kpi_table(pool: Api) -> None:
    api = pool
    study_id = _finished(api, SALTELLI)
    table = api.a.get(f"/studies/{study_id}/kpis", params={"sort": "index"}).json()
    assert table["count"] == 4 * (2 * 2 + 2)
    assert [r["index"] for r in table["data"]] == list(range(24))
    y = np.array([r["max_dte_rms"] for r in table["data"]], dtype=np.float64)
    assert np.all(np.isfinite(y)) and np.ptp(y) > 0
    problem = {"num_vars": 2, "names": list(PARAMETERS),
               "bounds": [[b["low"], b["high"]] for b in PARAMETERS.values()]}
    expected = sobol.analyze(problem, y, calc_second_order=True, num_resamples=NUM_RESAMPLES,
                             conf_level=CONF_LEVEL, seed=7)

    got = api.a.get(f"/studies/{study_id}/sensitivity", params={"kpi": "max_dte_rms"})
    assert got.status_code == 200, got.json()
    body = got.json()
    assert body["method"] == "saltelli" and body["kpi"] == "max_dte_rms"
    assert body["kpi_unit"] == "m"
    assert body["parameters"] == list(PARAMETERS) and body["runs"] == 24
    assert (body["conf_level"], body["num_resamples"], body["seed"]) == (0.95, 100, 7)
    for i, path in enumerate(PARAMETERS):
        for name in ("S1", "S1_conf", "ST", "ST_conf"):
            assert body["indices"][path][name] == pytest.approx(expected[name][i], abs=1e-12)
    [pair] = body["second_order"]
    assert pair["parameters"] == list(PARAMETERS)
    assert pair["S2"] == pytest.approx(expected["S2"][0, 1], abs=1e-12)
    assert pair["S2_conf"] == pytest.approx(expected["S2_conf"][0, 1], abs=1e-12)
    s1 = [body["indices"][p]["S1"] for p in PARAMETERS]
    band = float(np.sqrt(sum(body["indices"][p]["S1_conf"] ** 2 for p in PARAMETERS)))
    assert sum(s1) <= 1.0 + band, (s1, band)

    png = api.a.get(f"/studies/{study_id}/plots/sensitivity.png",
                    params={"kpi": "max_dte_rms"})
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content.startswith(PNG_MAGIC)

    # the study browser's page shows the same plot
    with TestClient(api.a.app, base_url="https://testserver", follow_redirects=False) as web:
        _sign_in(web, api.tenant_a.token)
        page = web.get(f"/ui/studies/{study_id}")
        assert page.status_code == 200
        src = f"/ui/studies/{study_id}/plots/sensitivity.png?kpi=max_dte_rms"
        assert f'<img src="{src}"' in page.text
        shown = web.get(src)
        assert shown.status_code == 200 and shown.content == png.content

    unknown = api.a.get(f"/studies/{study_id}/sensitivity", params={"kpi": "dte"})
    assert unknown.status_code == 422
    [problem_] = unknown.json()["detail"]
    assert problem_["loc"] == "query.kpi"
    assert problem_["msg"].startswith("unknown KPI 'dte'; one of: max_dte_rms, ")
    missing = api.a.get(f"/studies/{study_id}/sensitivity")
    assert missing.status_code == 422 and missing.json()["detail"][0]["loc"] == "query.kpi"
    # durability never ran: no run has a safety factor
    none = api.a.get(f"/studies/{study_id}/sensitivity",
                     params={"kpi": "min_safety_factor_bending"})
    assert none.status_code == 409
    assert none.json()["detail"] == ("24 of 24 runs have no value of min_safety_factor_bending: "
                                     "sensitivity indices need every run's value")
    assert api.b.get(f"/studies/{study_id}/sensitivity",
                     params={"kpi": "max_dte_rms"}).status_code == 404


def test_a_grid_study_and_an_unfinished_study_answer_409(api: Api) -> None:
    grid = _submit(api, {"mesh": {"kind": "constant"}, "analysis": LTI, "space": {
        "kind": "grid", "parameters": {"operating.pinion_torque": [100.0, 200.0]}}})
    for path in ("sensitivity", "plots/sensitivity.png"):
        got = api.a.get(f"/studies/{grid}/{path}", params={"kpi": "max_dte_rms"})
        assert got.status_code == 409
        assert got.json()["detail"] == ("sensitivity indices need a 'saltelli' or 'morris' "
                                        "space; this study's space is 'grid'")
    queued = _submit(api, {**SALTELLI, "space": {"kind": "morris", "trajectories": 2,
                                                 "seed": 3, "parameters": PARAMETERS}})
    got = api.a.get(f"/studies/{queued}/sensitivity", params={"kpi": "max_dte_rms"})
    assert got.status_code == 409
    assert got.json()["detail"] == ("6 of 6 runs have not succeeded: sensitivity indices of "
                                    "max_dte_rms need every run's value")


def test_morris_study_through_the_cli_and_its_optuna_export(pool: Api, app: FastAPI,
                                                           tmp_path: Path) -> None:
    api = pool
    morris = {**SALTELLI, "name": "morris", "space": {
        "kind": "morris", "trajectories": 4, "seed": 11, "parameters": PARAMETERS}}
    study_id = _finished(api, morris)
    runs = sorted(api.a.get(f"/studies/{study_id}/kpis").json()["data"],
                  key=lambda r: r["index"])
    assert len(runs) == 4 * 3
    runner = CliRunner()
    with serving(app) as url:
        env = {"HYPODYN_SERVER": url, "HYPODYN_TOKEN": api.tenant_a.token, "COLUMNS": "120"}
        plot = tmp_path / "morris.png"
        done = runner.invoke(cli, ["sensitivity", study_id, "--kpi", "max_dte_rms", "--json",
                                   "--plot", str(plot)], env=env)
        assert done.exit_code == 0, done.output
        result = json.loads(done.stdout)
        assert result == api.a.get(f"/studies/{study_id}/sensitivity",
                                   params={"kpi": "max_dte_rms"}).json()
        assert result["method"] == "morris" and result["runs"] == 12
        assert set(result["indices"]["damping.mesh_ratio"]) == {
            "mu", "mu_star", "sigma", "mu_star_conf"}
        assert plot.read_bytes().startswith(PNG_MAGIC)
        table = runner.invoke(cli, ["sensitivity", study_id, "--kpi", "max_dte_rms"], env=env)
        assert table.exit_code == 0 and "morris indices of max_dte_rms: 12 runs" in table.stdout

        storage = f"sqlite:///{tmp_path / 'optuna.db'}"
        done = runner.invoke(cli, ["export", study_id, "--optuna", storage, "--kpi",
                                   "max_dte_rms", "--kpi", "max_dynamic_factor", "--json"],
                             env=env)
        assert done.exit_code == 0, done.output
        summary = json.loads(done.stdout)
        assert summary == {"storage": storage, "study_name": f"morris ({study_id})",
                           "objectives": ["max_dte_rms", "max_dynamic_factor"],
                           "trials": 12, "complete": 12}
        again = runner.invoke(cli, ["export", study_id, "--optuna", storage], env=env)
        assert again.exit_code == 2
        assert f"already has a study named 'morris ({study_id})'; give --study-name" in (
            " ".join(again.output.split()))
        bad = runner.invoke(cli, ["export", study_id, "--optuna", storage, "--kpi", "dte"],
                            env=env)
        assert bad.exit_code == 2 and "--kpi: unknown KPI 'dte'" in bad.output

    loaded = optuna.load_study(study_name=f"morris ({study_id})", storage=storage)
    assert [d.name for d in loaded.directions] == ["MINIMIZE", "MINIMIZE"]
    assert loaded.metric_names == ["max_dte_rms", "max_dynamic_factor"]
    assert loaded.user_attrs["hypodyn_study_id"] == study_id
    trials = loaded.get_trials()
    assert [t.user_attrs["hypodyn_index"] for t in trials] == list(range(12))
    for trial, run in zip(trials, runs, strict=True):
        assert trial.state == optuna.trial.TrialState.COMPLETE
        assert trial.user_attrs["hypodyn_run_id"] == run["run_id"]
        assert trial.params == {p: run[f"param.{p}"] for p in PARAMETERS}
        assert trial.values == [run["max_dte_rms"], run["max_dynamic_factor"]]
        for path, bounds in PARAMETERS.items():
            dist = trial.distributions[path]
            assert isinstance(dist, optuna.distributions.FloatDistribution)
            assert (dist.low, dist.high) == (bounds["low"], bounds["high"])
