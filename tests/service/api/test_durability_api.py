"""Durability through the API on real parts, on SQLite and PostgreSQL: a small NLTV study of the
reference design (built-in LTCA mesh, 2 torques × 2 mesh frequencies, 8 recorded cycles) runs
on the embedded pool, then durability analyses of the study and of a run are queued through
the outbox, computed by the same pool from the stored tooth histories and read back: damage
table, K_v map, LDD/LRD, exports and plots. Bad input is 422 naming the field, another
project's resources are 404, and unfinished targets or results are 409."""

from __future__ import annotations

import csv
import importlib.metadata
import io
import json
import math
import uuid
from typing import Any

import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from service.db.models import Run, Study, ToothHistory
from service.db.session import session_factory, write_session
from tests.kit.api import Api
from tests.kit.factories import design_body
from tests.kit.waits import wait_for_state
from worker.embedded import start_embedded_pool, stop_embedded_pool

pytestmark = pytest.mark.integration

TORQUES = (200.0, 400.0)  # N·m
FREQUENCIES = (500.0, 1750.0)  # Hz
Z_PINION = 11
SPEEDS = tuple(60.0 * f / Z_PINION for f in FREQUENCIES)  # rpm
SPEC: dict[str, Any] = {
    "name": "durability", "mesh": {"kind": "builtin"},
    "analysis": {"kind": "nltv", "record_cycles": 8,
                 "sweep": {"start_hz": FREQUENCIES[0], "stop_hz": FREQUENCIES[1], "n": 2}},
    "space": {"kind": "list", "parameters": {"operating.pinion_torque": list(TORQUES)}}}
#: Rows of an analysis per Miner variant: (11 + 41 teeth) × 2 flanks × 2 modes.
ROWS_PER_VARIANT = (11 + 41) * 2 * 2
TIMEOUT_S = 60.0



def _wait(client: TestClient, path: str, done: tuple[str, ...]) -> dict[str, Any]:
    return wait_for_state(client, path, done, TIMEOUT_S, poll=0.05)


def _submit_study(api: Api, spec: dict[str, Any] = SPEC) -> str:
    design = api.a.post("/designs", json=design_body()).json()
    created = api.a.post("/studies", json={"design_id": design["id"], "spec": spec})
    assert created.status_code == 201, created.json()
    study_id: str = created.json()["id"]
    return study_id


def _finished_study(api: Api) -> tuple[str, list[dict[str, Any]]]:
    study_id = _submit_study(api)
    study = _wait(api.a, f"/studies/{study_id}", ("completed", "failed", "cancelled"))
    assert study["state"] == "completed", api.a.get(f"/studies/{study_id}/runs").json()
    runs = api.a.get(f"/studies/{study_id}/runs").json()["data"]
    return study_id, runs


def _analyse(client: TestClient, path: str, body: dict[str, Any] | None = None
             ) -> dict[str, Any]:
    created = client.post(path, json=body if body is not None else {})
    assert created.status_code == 202, created.json()
    assert created.headers["location"] == f"/api/v1/durability/{created.json()['id']}"
    analysis = _wait(client, f"/durability/{created.json()['id']}", ("succeeded", "failed"))
    assert analysis["state"] == "succeeded", analysis["error"]
    return analysis


def _damage(client: TestClient, analysis_id: str, **filters: str) -> list[dict[str, Any]]:
    page = client.get(f"/durability/{analysis_id}/damage", params=filters).json()
    assert page["count"] == len(page["data"])
    rows: list[dict[str, Any]] = page["data"]
    return rows


def _history_ids(api: Api, study_id: str) -> set[str]:
    with session_factory(api.settings)() as session:
        return {str(h) for h in session.scalars(select(ToothHistory.id).join(
            Run, Run.id == ToothHistory.run_id).where(Run.study_id == uuid.UUID(study_id)))}


def _by_key(rows: list[dict[str, Any]]) -> dict[tuple[Any, ...], dict[str, Any]]:
    return {(r["miner"], r["member"], r["flank"], r["mode"], r["tooth"]): r for r in rows}


def test_study_durability_damage_kv_map_provenance_and_exports(pool: Api) -> None:
    api = pool
    study_id, runs = _finished_study(api)
    analysis = _analyse(api.a, f"/studies/{study_id}/durability")
    assert analysis["scope"] == "study" and analysis["attempts"] == 1
    summary, provenance = analysis["summary"], analysis["provenance"]
    block = summary["block_duration_s"]
    assert block == 3600.0 and summary["miner_variants"] == ["elementary", "haibach"]

    rows = _damage(api.a, analysis["id"])
    assert len(rows) == 2 * ROWS_PER_VARIANT
    drive = [r for r in rows if r["flank"] == "drive"]
    for r in drive:
        assert r["passes_per_block"] > 0
        # one cycle from zero force per pass (ripple sub-cycles on top)
        assert r["main_cycles_per_block"] == pytest.approx(r["passes_per_block"], rel=1e-12)
        assert r["cycles_per_block"] >= r["passes_per_block"]
        assert 0.0 < r["damage_per_block"] < math.inf
        # life × damage = D_crit × block duration
        assert r["life_h"] * 3600.0 * r["damage_per_block"] == pytest.approx(
            r["critical_damage"] * block, rel=1e-12)
        assert r["safety_factor"] > 0 and r["static_ok"]
    coast = [r for r in rows if r["flank"] == "coast"]
    assert all(r["damage_per_block"] == 0.0 and r["life_h"] is None for r in coast)
    pinion = _damage(api.a, analysis["id"], miner="haibach", member="pinion", flank="drive",
                     mode="contact")
    assert [r["tooth"] for r in pinion] == list(range(11))
    t_eq = summary["equivalent_torque"]
    assert t_eq["bending"]["exponent"] == pytest.approx(8.7378, rel=1e-4)
    assert min(TORQUES) < t_eq["bending"]["torque"] < max(TORQUES)

    kv = api.a.get(f"/durability/{analysis['id']}/kv-map").json()
    assert kv["pinion_torque"] == list(TORQUES)
    assert kv["pinion_speed_rpm"] == pytest.approx(SPEEDS, rel=1e-12)
    shape = (len(TORQUES), len(SPEEDS))
    for name in ("dynamic_factor", "simulated", "contact_loss", "tooth_contact_loss"):
        assert (len(kv[name]), len(kv[name][0])) == shape, name
    assert all(all(row) for row in kv["simulated"])
    assert all(0.5 < x < 2.0 for row in kv["dynamic_factor"] for x in row)
    assert len(kv["points"]) == 4
    assert {p["run_id"] for p in kv["points"]} == {r["id"] for r in runs}

    histories = _history_ids(api, study_id)
    assert set(provenance["tooth_history_ids"]) == histories
    assert {h for p in kv["points"] for h in p["tooth_history_ids"]} == histories
    assert provenance["solver_version"] == importlib.metadata.version("hypodyn")
    assert provenance["study_id"] == study_id
    assert sorted(provenance["run_ids"]) == sorted(r["id"] for r in runs)
    assert set(provenance["material"]) == {"elementary", "haibach"}
    assert provenance["material"]["haibach"]["bending"]["miner"] == "haibach"
    assert provenance["stress_factors"]["pinion"]["drive"]["bending_pa_per_n"] == pytest.approx(
        25809.285, rel=1e-6)

    ldd = api.a.get(f"/durability/{analysis['id']}/ldd").json()
    assert len(ldd["torque_edges_n_m"]) == len(ldd["duration_s"]) + 1 == 11
    assert sum(ldd["duration_s"]) == pytest.approx(block, rel=1e-12)

    parquet = api.a.get(f"/durability/{analysis['id']}/export.parquet")
    assert parquet.status_code == 200
    table = pq.read_table(io.BytesIO(parquet.content))
    assert table.num_rows == 2 * ROWS_PER_VARIANT
    meta = table.schema.metadata
    units = json.loads(meta[b"hypodyn.units"])
    assert units["life_h"] == "h" and units["max_stress_pa"] == "Pa"
    assert set(json.loads(meta[b"hypodyn.provenance"])["tooth_history_ids"]) == histories
    exported = table.to_pylist()
    assert all(r["solver_version"] == provenance["solver_version"] for r in exported)
    assert all(math.isinf(r["life_h"]) for r in exported if r["flank"] == "coast")

    text = api.a.get(f"/durability/{analysis['id']}/export.csv").text
    comments = [line[2:] for line in text.splitlines() if line.startswith("# ")]
    header = dict(line.split(": ", 1) for line in comments)
    assert json.loads(header["hypodyn.units"])["damage_per_block"] == "1"
    assert json.loads(header["hypodyn.provenance"])["solver_version"] == provenance[
        "solver_version"]
    body = [line for line in text.splitlines() if not line.startswith("#")]
    records = list(csv.DictReader(body))
    assert len(records) == 2 * ROWS_PER_VARIANT
    assert float(records[0]["damage_per_block"]) == pytest.approx(
        _by_key(rows)[(records[0]["miner"], records[0]["member"], records[0]["flank"],
                       records[0]["mode"], int(records[0]["tooth"]))]["damage_per_block"],
        rel=1e-12)

    for plot in ("damage.png", "kv-map.png"):
        png = api.a.get(f"/durability/{analysis['id']}/plots/{plot}")
        assert png.status_code == 200 and png.content.startswith(b"\x89PNG"), plot
    assert api.a.get(f"/durability/{analysis['id']}/plots/damage.png",
                     params={"miner": "original"}).status_code == 422


def test_duty_time_doubles_damage_and_torque_follows_the_sn_exponent(pool: Api) -> None:
    api = pool
    study_id, _ = _finished_study(api)
    path = f"/studies/{study_id}/durability"

    def duty(torque: float, seconds: tuple[float, float]) -> list[dict[str, Any]]:
        return [{"pinion_speed_rpm": n, "pinion_torque": torque, "duration_s": t}
                for n, t in zip(SPEEDS, seconds, strict=True)]

    single = _analyse(api.a, path, {"duty": duty(400.0, (1000.0, 2600.0))})
    double = _analyse(api.a, path, {"duty": duty(400.0, (2000.0, 5200.0))})
    d1 = _by_key(_damage(api.a, single["id"], flank="drive"))
    d2 = _by_key(_damage(api.a, double["id"], flank="drive"))
    assert d1.keys() == d2.keys() and len(d1) == ROWS_PER_VARIANT
    for key, row in d1.items():
        assert d2[key]["damage_per_block"] == pytest.approx(2 * row["damage_per_block"],
                                                            rel=1e-9)
        assert d2[key]["life_h"] == pytest.approx(row["life_h"], rel=1e-9)  # life in hours
    assert [p["point"] for p in single["summary"]["duty"]] == ["run1:independent/0",
                                                               "run1:independent/1"]

    # 800 N·m scales the 400 N·m history by 2: one S-N slope (all below the knee), so
    # D(2T)/D(T) = 2^(k·p), p = 1 (σ_F ∝ F) or 1/2 (σ_H ∝ √F), as in tests/solver/test_durability.py
    base = _analyse(api.a, path, {"duty": duty(400.0, (1800.0, 1800.0))})
    scaled = _analyse(api.a, path, {"duty": duty(800.0, (1800.0, 1800.0))})
    assert all(p["torque_scale"] == 2.0 and p["simulated_torque"] == 400.0
               for p in scaled["summary"]["duty"])
    low = _analyse(api.a, path, {"duty": duty(200.0, (1800.0, 1800.0))})
    b = _by_key(_damage(api.a, base["id"], flank="drive"))
    s = _by_key(_damage(api.a, scaled["id"], flank="drive"))
    lo = _by_key(_damage(api.a, low["id"], flank="drive"))
    for key, row in b.items():
        power = 1.0 if key[3] == "bending" else 0.5
        k = row["sn_slope_below_knee"]
        assert s[key]["max_stress_pa"] < s[key]["sn_knee_stress_pa"]
        assert s[key]["damage_per_block"] / row["damage_per_block"] == pytest.approx(
            2.0 ** (k * power), rel=1e-9)
        # the simulated 200 and 400 N·m histories: damage goes with the peak force at k·p
        exponent = (math.log(row["damage_per_block"] / lo[key]["damage_per_block"])
                    / math.log(row["max_force_n"] / lo[key]["max_force_n"]))
        assert exponent == pytest.approx(k * power, rel=0.05), key


def test_run_durability_has_the_runs_kv_values_and_wear(pool: Api) -> None:
    api = pool
    study_id, runs = _finished_study(api)
    run = runs[1]
    analysis = _analyse(api.a, f"/runs/{run['id']}/durability",
                        {"miner_variants": ["haibach"], "wear_coefficient": 1e-17,
                         "required_life_h": 1000, "block_duration_s": 7200})
    assert analysis["scope"] == "run" and analysis["run_id"] == run["id"]
    rows = _damage(api.a, analysis["id"])
    assert len(rows) == ROWS_PER_VARIANT and {r["miner"] for r in rows} == {"haibach"}
    assert all(r["required_life_h"] == 1000 and r["block_duration_s"] == 7200 for r in rows)
    assert all(r["wear_depth_per_block_m"] > 0 for r in rows if r["flank"] == "drive")
    kv = api.a.get(f"/durability/{analysis['id']}/kv-map").json()
    assert kv["pinion_torque"] == [TORQUES[1]] and len(kv["dynamic_factor"][0]) == 2
    assert {p["run_id"] for p in kv["points"]} == {run["id"]}
    assert analysis["provenance"]["run_ids"] == [run["id"]]
    with session_factory(api.settings)() as session:
        own = {str(h) for h in session.scalars(select(ToothHistory.id).where(
            ToothHistory.run_id == uuid.UUID(run["id"])))}
    assert set(analysis["provenance"]["tooth_history_ids"]) == own
    listed = api.a.get(f"/studies/{study_id}/durability").json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == analysis["id"]


def _problems(response: Any) -> dict[str, str]:
    assert response.status_code == 422, response.json()
    return {p["loc"]: p["msg"] for p in response.json()["detail"]}


def test_bad_input_other_projects_and_unfinished_targets(api: Api) -> None:
    study_id = _submit_study(api)  # no pool yet: its runs stay queued
    run_id = api.a.get(f"/studies/{study_id}/runs").json()["data"][0]["id"]
    queued = api.a.post(f"/runs/{run_id}/durability", json={})
    assert queued.status_code == 409 and queued.json()["detail"].startswith("run is queued")
    assert api.a.post(f"/studies/{study_id}/durability").status_code == 409

    start_embedded_pool(api.settings)
    try:
        _wait(api.a, f"/studies/{study_id}", ("completed",))
    finally:
        stop_embedded_pool()
    path = f"/studies/{study_id}/durability"
    bad = {
        "duty.0.duration_s": {"duty": [{"pinion_speed_rpm": SPEEDS[0], "duration_s": -1.0}]},
        "material.bending.knee_stres": {"material": {"bending": {"knee_stres": 1e9}}},
        "material.contact.miner": {"material": {"contact": {"miner": "original"}}},
        "duty.0.pinion_speed_rpm": {"duty": [{"pinion_speed_rpm": 5000.0, "duration_s": 1.0}]},
        "duty.1.point": {"duty": [{"point": "run0:independent/1", "duration_s": 1.0},
                                  {"point": "run9:independent/0", "duration_s": 1.0}]},
        "stress_factors.wheel": {"stress_factors": {"wheel": {}}},
        "stress_factors.pinion.drive": {"stress_factors": {"pinion": {"drive": {
            "bending": -1.0}}}},
        "required_life_h": {"required_life_h": 0},
        "miner_variants.0": {"miner_variants": ["palmgren"]},
        "duty_cycle": {"duty_cycle": []},
    }
    for loc, body in bad.items():
        assert loc in _problems(api.a.post(path, json=body)), loc
    mixed = _problems(api.a.post(path, json={"duty": [
        {"pinion_speed_rpm": SPEEDS[0], "duration_s": 1.0},
        {"pinion_speed_rpm": SPEEDS[1], "time_share": 1.0}]}))
    assert "every point a duration_s" in next(iter(mixed.values()))

    # queued (no pool): results are 409; another project sees nothing of it
    created = api.a.post(path, json={})
    assert created.status_code == 202
    analysis_id = created.json()["id"]
    pending = api.a.get(f"/durability/{analysis_id}/damage")
    assert pending.status_code == 409 and "queued" in pending.json()["detail"]
    for url in (f"/durability/{analysis_id}", f"/durability/{analysis_id}/damage",
                f"/durability/{analysis_id}/kv-map", f"/durability/{analysis_id}/export.csv",
                f"/durability/{analysis_id}/plots/damage.png"):
        other = api.b.get(url)
        assert other.status_code == 404, url
        assert other.json()["detail"] == "durability analysis not found", url
    assert api.b.post(f"/runs/{run_id}/durability", json={}).json()["detail"] == "run not found"
    assert api.b.post(path, json={}).json()["detail"] == "study not found"
    assert api.b.get(f"/studies/{study_id}/durability").status_code == 404
    assert api.anon.get(f"/durability/{analysis_id}").status_code == 401

    start_embedded_pool(api.settings)  # the queued analysis is sent at start
    try:
        done = _wait(api.a, f"/durability/{analysis_id}", ("succeeded", "failed"))
    finally:
        stop_embedded_pool()
    assert done["state"] == "succeeded", done["error"]

    # a study whose runs vary more than the torque: analyse each run instead
    with write_session(api.settings) as session:
        study = session.get_one(Study, uuid.UUID(study_id))
        spec = {**SPEC, "space": {"kind": "list", "parameters": {
            "damping.mesh_ratio": [0.03, 0.05]}}}
        varied = Study(project_id=study.project_id, design_id=study.design_id, spec=spec,
                       state="completed", n_runs=2)
        session.add(varied)
        session.flush()
        for i, ratio in enumerate((0.03, 0.05)):
            session.add(Run(study_id=varied.id, index=i, state="succeeded",
                            parameters={"damping.mesh_ratio": ratio}))
        varied_id = varied.id
    conflict = api.a.post(f"/studies/{varied_id}/durability", json={})
    assert conflict.status_code == 409 and "damping.mesh_ratio" in conflict.json()["detail"]
