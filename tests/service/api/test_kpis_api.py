"""Stored KPIs on real parts, on SQLite and PostgreSQL: a small NLTV study (built-in LTCA mesh,
2 torques × 2 mesh frequencies) runs on the embedded pool; each run that succeeds has its
``run_kpis`` row (equal to :func:`service.kpis.run_kpis` of its points) and its
``run_parameters`` rows; a study durability analysis fills the safety-factor and damage
columns of every run it read. ``GET /studies/{id}/kpis`` (JSON, CSV, Parquet) serves one row
per run, filtered in SQL on KPIs and parameters and sorted; bad filters are 422 at
``query.filter``, another project's study 404; runs without a row get one on first read."""

from __future__ import annotations

import csv
import io
import json
import uuid
from typing import Any

import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import delete, select, update

from service.db.models import DurabilityDamage, RunKpi, RunParameter
from service.db.session import session_factory, write_session
from service.kpis import KPI_FIELDS, is_continuation, kpi_values, run_curves, run_kpis
from tests.kit.api import Api
from tests.kit.factories import design_body
from tests.kit.waits import wait_for_state
from tests.service.web.test_web_pages import _sign_in

pytestmark = pytest.mark.integration

TORQUES = (200.0, 400.0)  # N·m
PARAM = "param.operating.pinion_torque"
SPEC: dict[str, Any] = {
    "name": "kpis", "mesh": {"kind": "builtin"},
    "analysis": {"kind": "nltv", "record_cycles": 8,
                 "sweep": {"start_hz": 500.0, "stop_hz": 1750.0, "n": 2}},
    "space": {"kind": "list", "parameters": {"operating.pinion_torque": list(TORQUES)}}}
TIMEOUT_S = 60.0



def _wait(client: TestClient, path: str, done: tuple[str, ...]) -> dict[str, Any]:
    return wait_for_state(client, path, done, TIMEOUT_S, poll=0.05)


def _submit(api: Api) -> str:
    design = api.a.post("/designs", json=design_body()).json()
    created = api.a.post("/studies", json={"design_id": design["id"], "spec": SPEC})
    assert created.status_code == 201, created.json()
    study_id: str = created.json()["id"]
    return study_id


def _stored(api: Api, study_id: str) -> dict[str, dict[str, Any]]:
    """The study's ``run_kpis`` rows by run id, as column → value."""
    with session_factory(api.settings)() as session:
        rows = session.scalars(select(RunKpi).where(RunKpi.study_id == uuid.UUID(study_id)))
        return {str(r.run_id): {k: getattr(r, k) for k in KPI_FIELDS} for r in rows}


def _parameters(api: Api, study_id: str) -> dict[str, list[tuple[str, float]]]:
    with session_factory(api.settings)() as session:
        rows = session.scalars(select(RunParameter).where(
            RunParameter.study_id == uuid.UUID(study_id)))
        out: dict[str, list[tuple[str, float]]] = {}
        for r in rows:
            out.setdefault(str(r.run_id), []).append((r.path, r.value))
        return out


def _kpis(client: TestClient, study_id: str, *filters: str, **params: str
          ) -> list[dict[str, Any]]:
    answer = client.get(f"/studies/{study_id}/kpis",
                        params=[("filter", f) for f in filters] + list(params.items()))
    assert answer.status_code == 200, answer.json()
    page = answer.json()
    assert page["count"] == len(page["data"])
    rows: list[dict[str, Any]] = page["data"]
    return rows


def _index(rows: list[dict[str, Any]]) -> list[int]:
    return [r["index"] for r in rows]


def _csv_rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def test_kpis_stored_on_success_served_filtered_and_filled_by_durability(pool: Api) -> None:
    api = pool
    study_id = _submit(api)
    study = _wait(api.a, f"/studies/{study_id}", ("completed", "failed", "cancelled"))
    assert study["state"] == "completed"
    runs = sorted(api.a.get(f"/studies/{study_id}/runs").json()["data"],
                  key=lambda r: r["index"])

    # stored when the run succeeded: run_kpis of its points, parameters as rows
    stored = _stored(api, study_id)
    assert set(stored) == {r["id"] for r in runs}
    for run in runs:
        points = api.a.get(f"/runs/{run['id']}/points").json()["data"]
        expected = kpi_values(run_kpis(run_curves(points, continuation=is_continuation(SPEC))))
        assert {k: stored[run["id"]][k] for k in expected} == expected
        assert stored[run["id"]]["points"] == 2 and stored[run["id"]]["max_dte_rms"] > 0
        assert stored[run["id"]]["min_safety_factor_bending"] is None  # no durability yet
    assert _parameters(api, study_id) == {
        r["id"]: [("operating.pinion_torque", t)] for r, t in zip(runs, TORQUES, strict=True)}

    # one row per run: identity, the parameter, every KPI
    rows = _kpis(api.a, study_id)
    assert _index(rows) == [0, 1]
    assert [r[PARAM] for r in rows] == list(TORQUES)
    for row, run in zip(rows, runs, strict=True):
        assert (row["run_id"], row["state"], row["reused_from"]) == (run["id"], "succeeded",
                                                                     None)
        assert {k: row[k] for k in KPI_FIELDS} == stored[run["id"]]

    # CSV and Parquet agree with the JSON
    answer = api.a.get(f"/studies/{study_id}/kpis.csv")
    assert answer.status_code == 200 and answer.headers["content-type"].startswith("text/csv")
    records = _csv_rows(answer.text)
    assert [int(r["index"]) for r in records] == [0, 1]
    for record, row in zip(records, rows, strict=True):
        assert record["run_id"] == row["run_id"] and float(record[PARAM]) == row[PARAM]
        for k in ("max_dte_rms", "max_dte_rms_hz", "max_pair_force", "hysteresis_width_hz"):
            assert float(record[k]) == row[k], k
        assert record["min_safety_factor_bending"] == ""
    table = pq.read_table(io.BytesIO(api.a.get(f"/studies/{study_id}/kpis.parquet").content))
    assert table.to_pylist() == [{**r, "reused_from": None} for r in rows]
    meta = table.schema.metadata
    units = json.loads(meta[b"hypodyn.units"])
    assert (units["max_dte_rms"], units["max_pair_force"], units[PARAM]) == ("m", "N", "SI")
    assert meta[b"hypodyn.study_id"].decode() == study_id
    assert meta[b"hypodyn.table"] == b"kpis"

    # filters on a parameter and on a KPI, in SQL; sorting
    assert _index(_kpis(api.a, study_id, f"{PARAM}>300")) == [1]
    assert _index(_kpis(api.a, study_id, f"{PARAM}<=200", "state=succeeded")) == [0]
    forces = [r["max_pair_force"] for r in rows]
    assert forces[1] > forces[0]  # twice the torque
    middle = (forces[0] + forces[1]) / 2
    assert _index(_kpis(api.a, study_id, f"max_pair_force>{middle!r}")) == [1]
    assert _index(_kpis(api.a, study_id, f"max_pair_force<{middle!r}", f"{PARAM}>300")) == []
    assert _index(_kpis(api.a, study_id, sort="max_pair_force", order="desc")) == [1, 0]
    assert _index(_kpis(api.a, study_id, sort=PARAM, order="desc")) == [1, 0]
    assert _index(_kpis(api.a, study_id, "contact_loss=false")) == [
        i for i, r in enumerate(rows) if not r["contact_loss"]]
    assert _csv_rows(api.a.get(f"/studies/{study_id}/kpis.csv",
                               params={"filter": f"{PARAM}>300"}).text)[0]["index"] == "1"

    with TestClient(api.a.app, base_url="https://testserver", follow_redirects=False) as web:
        _sign_in(web, api.tenant_a.token)
        page = web.get(f"/ui/studies/{study_id}").text
    assert "max DTE RMS" in page and "min SF bending" not in page

    # a study durability analysis fills the durability columns of both runs
    created = api.a.post(f"/studies/{study_id}/durability", json={})
    assert created.status_code == 202, created.json()
    analysis = _wait(api.a, f"/durability/{created.json()['id']}", ("succeeded", "failed"))
    assert analysis["state"] == "succeeded", analysis["error"]
    with session_factory(api.settings)() as session:
        damage = session.scalars(select(DurabilityDamage).where(
            DurabilityDamage.analysis_id == uuid.UUID(analysis["id"]))).all()
    least = {mode: min(d.safety_factor for d in damage
                       if d.mode == mode and d.safety_factor is not None)
             for mode in ("bending", "contact")}
    worst = max(d.damage_per_block for d in damage)
    assert worst > 0
    after = _stored(api, study_id)
    for run in runs:
        assert after[run["id"]]["min_safety_factor_bending"] == least["bending"]
        assert after[run["id"]]["min_safety_factor_contact"] == least["contact"]
        assert after[run["id"]]["max_damage_per_block"] == worst
        assert {k: after[run["id"]][k] for k in expected} == {k: stored[run["id"]][k]
                                                              for k in expected}
    served = _kpis(api.a, study_id, f"min_safety_factor_bending>={least['bending']!r}")
    assert _index(served) == [0, 1] and served[0]["max_damage_per_block"] == worst
    assert _index(_kpis(api.a, study_id,
                        f"min_safety_factor_bending<{least['bending']!r}")) == []

    # a newer analysis of run 1 alone (ten times the required life) replaces its columns only
    created = api.a.post(f"/runs/{runs[1]['id']}/durability", json={"required_life_h": 30000})
    assert created.status_code == 202, created.json()
    single = _wait(api.a, f"/durability/{created.json()['id']}", ("succeeded", "failed"))
    assert single["state"] == "succeeded", single["error"]
    with session_factory(api.settings)() as session:
        own = session.scalars(select(DurabilityDamage).where(
            DurabilityDamage.analysis_id == uuid.UUID(single["id"]))).all()
    own_least = min(d.safety_factor for d in own
                    if d.mode == "bending" and d.safety_factor is not None)
    assert own_least < least["bending"]  # a longer life asks for more: smaller margins
    after = _stored(api, study_id)
    assert after[runs[1]["id"]]["min_safety_factor_bending"] == own_least
    assert after[runs[0]["id"]]["min_safety_factor_bending"] == least["bending"]
    assert _index(_kpis(api.a, study_id,
                        f"min_safety_factor_bending<{least['bending']!r}")) == [1]

    # the study page's runs table shows the stored KPIs, and the durability columns now
    with write_session(api.settings) as session:
        kept = session.scalars(select(RunKpi).where(RunKpi.run_id == uuid.UUID(runs[0]["id"]))
                               ).one()
        kept.max_dte_rms = 1.234e-3  # a value no live computation gives: 1234 µm shown
    with TestClient(api.a.app, base_url="https://testserver", follow_redirects=False) as web:
        _sign_in(web, api.tenant_a.token)
        page = web.get(f"/ui/studies/{study_id}").text
    assert "min SF bending" in page and "max damage (per block)" in page
    assert ">1234<" in page and f"{least['bending']:.4g}" in page
    with write_session(api.settings) as session:
        session.execute(update(RunKpi).where(RunKpi.run_id == uuid.UUID(runs[0]["id"]))
                        .values(max_dte_rms=after[runs[0]["id"]]["max_dte_rms"]))

    # runs from before migration 0008 (no rows): computed and stored on first read
    with write_session(api.settings) as session:
        session.execute(delete(RunKpi).where(RunKpi.study_id == uuid.UUID(study_id)))
        session.execute(delete(RunParameter).where(RunParameter.study_id == uuid.UUID(study_id)))
    assert _stored(api, study_id) == {}
    assert _index(_kpis(api.a, study_id, f"{PARAM}>300")) == [1]
    assert _stored(api, study_id) == after  # durability columns from the newest analysis
    assert _parameters(api, study_id) == {
        r["id"]: [("operating.pinion_torque", t)] for r, t in zip(runs, TORQUES, strict=True)}


def test_bad_filters_and_other_projects(api: Api) -> None:
    study_id = _submit(api)  # no pool: its runs stay queued, without KPIs
    rows = _kpis(api.a, study_id)
    assert [(r["state"], r["max_dte_rms"], r[PARAM]) for r in rows] == [
        ("queued", None, t) for t in TORQUES]
    assert _index(_kpis(api.a, study_id, f"{PARAM}>300")) == [1]
    assert _kpis(api.a, study_id, "max_dte_rms>0") == []  # no KPI yet: never matches

    cases = {
        "max_dte_rms 1": "'max_dte_rms 1' is not 'column op value' with op one of "
                         "> >= < <= = !=",
        "max_dte_rms>abc": "column 'max_dte_rms' needs a number, not 'abc'",
        "max_dte_rms>inf": "column 'max_dte_rms' needs a finite number, not 'inf'",
        "state>queued": "column 'state' is not a number: only = and != apply, not >",
        "contact_loss=maybe": "column 'contact_loss' needs true or false, not 'maybe'",
    }
    for text, msg in cases.items():
        answer = api.a.get(f"/studies/{study_id}/kpis", params={"filter": text})
        assert answer.status_code == 422, text
        assert answer.json()["detail"] == [{"loc": "query.filter", "msg": msg}], text
    for text, what in (("param.geometry.backlash<1", "parameter 'param.geometry.backlash'"),
                       ("dte_rms>1", "column 'dte_rms'")):
        answer = api.a.get(f"/studies/{study_id}/kpis.csv", params={"filter": text})
        assert answer.status_code == 422, text
        [item] = answer.json()["detail"]
        assert item["loc"] == "query.filter"
        assert item["msg"].startswith(f"unknown {what}; columns: index, state, max_dte_rms,")
        assert item["msg"].endswith(f", {PARAM}")
    answer = api.a.get(f"/studies/{study_id}/kpis", params={"sort": "speed"})
    assert answer.status_code == 422
    assert [p["loc"] for p in answer.json()["detail"]] == ["query.sort"]
    assert api.a.get(f"/studies/{study_id}/kpis", params={"order": "up"}).status_code == 422

    for path in ("kpis", "kpis.csv", "kpis.parquet"):
        answer = api.b.get(f"/studies/{study_id}/{path}")
        assert answer.status_code == 404 and answer.json()["detail"] == "study not found"
    assert api.a.get(f"/studies/{uuid.uuid4()}/kpis").status_code == 404
