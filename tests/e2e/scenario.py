"""The acceptance scenario, the same in both modes, over real HTTP against a running server.

A client of one project stores the reference design, uploads an LTCA file in the neutral
format, submits a multi-run NLTV study over a grid of pinion torque × mesh damping ratio,
watches its progress with plain httpx, then fetches the result table, one per-tooth force
history and the Parquet exports, and checks each against the physics it must show.
"""

from __future__ import annotations

import io
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pyarrow.parquet as pq  # type: ignore[import-untyped]

from service.client import TERMINAL_STUDY_STATES, HypodynClient
from solver.ltca.builtin import generate_ltca
from solver.ltca.format import dumps_csv
from solver.reference import reference_design
from tests.e2e.procs import ROOT, Stack

REFERENCE_DESIGN = ROOT / "solver" / "data" / "reference-design.json"
#: The study's parameter space: a grid, 4 × 3 = 12 runs.
TORQUES_NM = [200.0, 300.0, 400.0, 500.0]
MESH_DAMPING_RATIOS = [0.04, 0.055, 0.07]
N_RUNS = len(TORQUES_NM) * len(MESH_DAMPING_RATIOS)
#: Mesh frequencies of every run's sweep (independent points), Hz.
START_HZ, STOP_HZ, N_POINTS = 800.0, 2400.0, 4
SWEEP: dict[str, Any] = {"start_hz": START_HZ, "stop_hz": STOP_HZ, "n": N_POINTS,
                         "mode": "independent"}
FREQUENCIES_HZ = np.linspace(START_HZ, STOP_HZ, N_POINTS)
#: Roll angles per mesh cycle of the uploaded LTCA (modest: a small upload, fast synthesis).
LTCA_N_ROLL = 12
LTCA_TORQUE_NM = 300.0
#: Bounds of the waits, s.
STUDY_TIMEOUT_S = 150.0
POLL_S = 0.05
#: Paths the OpenAPI document must list (both modes serve the same API).
REQUIRED_PATHS = {
    "/api/v1/designs": {"post", "get"},
    "/api/v1/designs/{design_id}/ltca": {"post", "get"},
    "/api/v1/studies": {"post", "get"},
    "/api/v1/studies/{study_id}": {"get"},
    "/api/v1/studies/{study_id}/runs": {"get"},
    "/api/v1/studies/{study_id}/points": {"get"},
    "/api/v1/studies/{study_id}/export.parquet": {"get"},
    "/api/v1/studies/{study_id}/tooth-histories.parquet": {"get"},
    "/api/v1/runs/{run_id}/tooth-histories": {"get"},
    "/api/v1/runs/{run_id}/tooth-history": {"get"},
}
#: Counters of GET /studies/{id} that may only grow while a study runs normally, and those
#: that may only shrink.
GROWING = ("succeeded", "points_done", "chunks_done")
SHRINKING = ("queued",)
RUN_STATES = ("queued", "running", "succeeded", "failed", "failed_resource", "cancelled")
STUDY_STATE_ORDER = ("queued", "running", "completed")


@dataclass
class ScenarioReport:
    """What one pass of the scenario saw: ids, the progress snapshots, the runs, timings."""

    study_id: str = ""
    runs: list[dict[str, Any]] = field(default_factory=list)
    snapshots: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)


def ltca_csv_text() -> str:
    """The neutral-format CSV of the built-in LTCA of the reference design at 300 N·m."""
    return dumps_csv(generate_ltca(reference_design(), [LTCA_TORQUE_NM], n_roll=LTCA_N_ROLL))


def study_spec(dataset_id: str) -> dict[str, Any]:
    """The NLTV study: multi-point mesh from the uploaded dataset, a 4 × 3 grid, 4 points."""
    return {
        "name": "e2e torque x mesh damping",
        "mesh": {"kind": "ltca", "ltca_dataset_id": dataset_id, "model": "multi"},
        "analysis": {"kind": "nltv", "sweep": SWEEP, "record_cycles": 8,
                     "store_tooth_histories": True},
        "space": {"kind": "grid", "parameters": {
            "operating.pinion_torque": TORQUES_NM,
            "damping.mesh_ratio": MESH_DAMPING_RATIOS}},
    }


def check_openapi(url: str) -> dict[str, Any]:
    """GET /openapi.json (open, no token): the study and results paths with their methods."""
    response = httpx.get(f"{url}/openapi.json", timeout=30.0)
    assert response.status_code == 200, response.text[:500]
    assert response.headers["content-type"].startswith("application/json")
    doc: dict[str, Any] = response.json()
    assert doc["openapi"].startswith("3."), doc.get("openapi")
    missing = {p: sorted(m - set(doc["paths"].get(p, {}))) for p, m in REQUIRED_PATHS.items()
               if not m <= set(doc["paths"].get(p, {}))}
    assert not missing, f"OpenAPI lacks {missing}; it lists {sorted(doc['paths'])}"
    return doc


def _watch(http: httpx.Client, study_id: str, report: ScenarioReport) -> dict[str, Any]:
    """Poll GET /studies/{id} with plain httpx until the study is terminal, asserting on every
    snapshot that the counts are consistent and move one way only; the final study."""
    deadline = time.monotonic() + STUDY_TIMEOUT_S
    previous: dict[str, Any] | None = None
    while True:
        response = http.get(f"/api/v1/studies/{study_id}")
        assert response.status_code == 200, response.text
        study: dict[str, Any] = response.json()
        p = study["progress"]
        report.snapshots.append({"state": study["state"], **p})
        assert sum(p[s] for s in RUN_STATES) == N_RUNS, p
        assert p["points_total"] == N_RUNS * N_POINTS, p
        assert 0 <= p["points_done"] <= p["points_total"], p
        assert 0 <= p["chunks_done"] <= p["chunks_total"], p
        assert p["failed"] == p["failed_resource"] == p["cancelled"] == 0, p
        if previous is not None:
            q = previous["progress"]
            for name in GROWING:
                assert p[name] >= q[name], f"{name} went back: {q[name]} -> {p[name]}"
            for name in SHRINKING:
                assert p[name] <= q[name], f"{name} went up: {q[name]} -> {p[name]}"
            assert (STUDY_STATE_ORDER.index(study["state"])
                    >= STUDY_STATE_ORDER.index(previous["state"])), (previous["state"],
                                                                     study["state"])
        previous = study
        if study["state"] in TERMINAL_STUDY_STATES:
            return study
        assert time.monotonic() < deadline, (
            f"study {study_id} still {study['state']} after {STUDY_TIMEOUT_S:g} s: {p}")
        time.sleep(POLL_S)


def _check_rows(rows: list[dict[str, Any]], runs: list[dict[str, Any]]) -> None:
    """The result table: exactly one row per (run, point), plausible physics in each."""
    assert len(rows) == N_RUNS * N_POINTS, len(rows)
    keys = {(r["run_index"], r["direction"], r["point_index"]) for r in rows}
    assert keys == {(i, "independent", k) for i in range(N_RUNS) for k in range(N_POINTS)}
    by_index = {r["index"]: r for r in runs}
    for row in rows:
        where = f"run {row['run_index']} point {row['point_index']}"
        run = by_index[row["run_index"]]
        assert row["run_id"] == run["id"] and row["parameters"] == run["parameters"], where
        assert math.isclose(row["mesh_frequency_hz"], FREQUENCIES_HZ[row["point_index"]],
                            rel_tol=1e-9), where
        assert row["status"] == "periodic" and row["period"] >= 1, (where, row["status"])
        assert row["regime"] in ("no_impact", "single_sided", "double_sided"), where
        assert 0 < row["dte_rms"] < 1e-4, (where, row["dte_rms"])  # below 100 µm
        assert row["dte_peak_to_peak"] >= 2 * row["dte_rms"] * 0.99, where
        assert 1.0 <= row["dynamic_factor"] <= 3.0, (where, row["dynamic_factor"])
        assert 0 < row["dynamic_force_rms"] < row["mean_force"], where
        assert row["max_pair_force"] > 0, where
    # the mean mesh force follows the pinion torque: the same force per N·m in every run
    per_nm = [r["mean_force"] / r["parameters"]["operating.pinion_torque"] for r in rows]
    assert max(per_nm) / min(per_nm) < 1.05, (min(per_nm), max(per_nm))


def _check_tooth_history(hd: HypodynClient, run: dict[str, Any],
                         rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One slice (run, point 0, one pair): equal-length arrays over one engagement, the force
    rising from ~0 to a kN-scale peak and back to ~0."""
    index = hd.tooth_histories(run["id"])
    assert index, f"run {run['index']} stored no tooth history"
    assert {h["point_index"] for h in index} == set(range(N_POINTS)), index
    entry = min(index, key=lambda h: (h["point_index"], h["pair"]))
    history = hd.tooth_history(run["id"], point=entry["point_index"], pair=entry["pair"],
                               direction=entry["direction"])
    assert (history["run_id"], history["pair"], history["point_index"]) == (
        run["id"], entry["pair"], entry["point_index"])
    assert history["units"] == {"time": "s", "roll_angle": "rad", "force": "N",
                                "quasi_static_force": "N"}
    n = history["n_samples"]
    assert n == entry["n_samples"] > 50, n
    arrays = {k: np.asarray(history[k], dtype=float)
              for k in ("time", "roll_angle", "force", "quasi_static_force")}
    assert {k: a.shape for k, a in arrays.items()} == dict.fromkeys(arrays, (n,))
    assert all(np.isfinite(a).all() for a in arrays.values())
    assert (np.diff(arrays["time"]) > 0).all() and (np.diff(arrays["roll_angle"]) > 0).all()
    force, qs = arrays["force"], arrays["quasi_static_force"]
    peak = float(force.max())
    assert 1e3 <= peak <= 1e5, peak  # kN scale
    assert force.min() >= 0.0  # a tooth pair pushes, never pulls
    assert force[0] <= 0.02 * peak and force[-1] <= 0.02 * peak, (force[:3], force[-3:])
    assert 0.5 <= peak / qs.max() <= 2.0, (peak, qs.max())
    (point,) = [r for r in rows if r["run_index"] == run["index"]
                and r["point_index"] == entry["point_index"]]
    assert math.isclose(history["mesh_frequency_hz"], point["mesh_frequency_hz"])
    # one pair's peak is at most the point's largest tooth-pair force, and of its size
    assert 0.5 * point["max_pair_force"] <= peak <= point["max_pair_force"] * (1 + 1e-6)
    return history


def _check_exports(hd: HypodynClient, http: httpx.Client, study: dict[str, Any],
                   rows: list[dict[str, Any]], tmp: Path) -> None:
    """The Parquet export: one row per point, the API's values, units and provenance in the
    schema metadata; the tooth-history export: every sample of every stored history."""
    study_id = study["id"]
    response = http.get(f"/api/v1/studies/{study_id}/export.parquet")
    assert response.status_code == 200, response.text[:500]
    assert response.headers["content-type"] == "application/vnd.apache.parquet"
    assert f'filename="study-{study_id}-points.parquet"' in response.headers[
        "content-disposition"]
    out = tmp / "points.parquet"
    hd.export(study_id, out)
    table = pq.read_table(out)
    assert table.num_rows == N_RUNS * N_POINTS == len(rows)
    for column in ("run_id", "run_index", "param.operating.pinion_torque",
                   "param.damping.mesh_ratio", "direction", "point_index",
                   "mesh_frequency_hz", "dte_rms", "dynamic_factor", "max_pair_force"):
        assert column in table.column_names, (column, table.column_names)
    meta = {k.decode(): v.decode() for k, v in table.schema.metadata.items()}
    units = json.loads(meta["hypodyn.units"])
    assert units["mesh_frequency_hz"] == "Hz" and units["dte_rms"] == "m"
    assert units["dynamic_force_rms"] == "N" and units["dynamic_factor"] == "1"
    assert units["angular_dte_rms"] == "rad"
    assert meta["hypodyn.study_id"] == study_id and meta["hypodyn.table"] == "points"
    assert meta["hypodyn.design_id"] == study["design_id"]
    exported = {(r["run_index"], r["point_index"]): r for r in table.to_pylist()}
    for row in rows:
        e = exported[(row["run_index"], row["point_index"])]
        assert e["run_id"] == row["run_id"] and e["run_state"] == "succeeded"
        assert e["dte_rms"] == row["dte_rms"] and e["dynamic_factor"] == row["dynamic_factor"]
        assert e["param.operating.pinion_torque"] == row["parameters"][
            "operating.pinion_torque"]

    histories = pq.read_table(io.BytesIO(hd.export_tooth_histories(study_id)))
    expected = sum(h["n_samples"] for r in {row["run_id"] for row in rows}
                   for h in hd.tooth_histories(r))
    assert histories.num_rows == expected > 0
    assert json.loads(histories.schema.metadata[b"hypodyn.units"])["force"] == "N"


def run_scenario(stack: Stack, tmp: Path) -> ScenarioReport:
    """The whole scenario against ``stack``; what it saw (assertion errors on any deviation)."""
    report = ScenarioReport()
    t0 = time.monotonic()
    check_openapi(stack.url)
    auth = {"Authorization": f"Bearer {stack.token}"}
    with (HypodynClient(stack.url, stack.token) as hd,
          httpx.Client(base_url=stack.url, headers=auth, timeout=60.0) as http):
        health = hd.health()
        assert health["status"] == "ok" and health["mode"] == stack.mode, health
        assert health["database"] == {"reachable": True, "dialect": stack.dialect,
                                      "error": None}, health
        assert httpx.get(f"{stack.url}/api/v1/designs").status_code == 401  # no token

        design = hd.create_design(REFERENCE_DESIGN)
        # the same design again, with plain httpx: 200 and the same resource (idempotent)
        again = http.post("/api/v1/designs", content=REFERENCE_DESIGN.read_bytes(),
                          headers={"Content-Type": "application/json"})
        assert again.status_code == 200 and again.json()["id"] == design["id"], again.text

        ltca_file = tmp / "reference-300Nm.csv"
        ltca_file.write_text(ltca_csv_text(), encoding="utf-8")
        dataset = hd.upload_ltca(design["id"], ltca_file, source_tool="hypodyn built-in LTCA",
                                 notes=f"n_roll={LTCA_N_ROLL}")
        assert dataset["design_id"] == design["id"] and dataset["file_format"] == "csv"
        assert dataset["size_bytes"] == ltca_file.stat().st_size
        summary = dataset["summary"]
        assert summary["torques"] == [LTCA_TORQUE_NM] and summary["n_roll"] == [LTCA_N_ROLL]
        assert len(summary["pairs"]) >= 2, summary["pairs"]  # a multi-point mesh
        report.timings["setup_s"] = time.monotonic() - t0

        t_submit = time.monotonic()
        created = hd.submit_study(design["id"], study_spec(dataset["id"]),
                                  idempotency_key=f"e2e-{stack.mode}")
        assert created["n_runs"] == N_RUNS and created["state"] in ("queued", "running")
        report.study_id = created["id"]
        study = _watch(http, created["id"], report)
        report.timings["study_s"] = time.monotonic() - t_submit
        p = study["progress"]
        assert study["state"] == "completed", (study, hd.runs(created["id"]))
        assert p["succeeded"] == N_RUNS and p["queued"] == p["running"] == 0, p
        assert p["points_done"] == p["points_total"] == N_RUNS * N_POINTS, p
        assert p["chunks_done"] == p["chunks_total"] > N_RUNS, p  # several chunks per run
        assert study["finished"] is not None
        seen = [s["points_done"] for s in report.snapshots]
        assert len(set(seen)) >= 3, f"progress never observed moving: {seen}"

        runs = hd.runs(created["id"])
        report.runs = runs
        assert [r["index"] for r in runs] == list(range(N_RUNS))
        assert [(r["parameters"]["operating.pinion_torque"],
                 r["parameters"]["damping.mesh_ratio"]) for r in runs] == list(
            itertools.product(TORQUES_NM, MESH_DAMPING_RATIOS))
        for r in runs:
            assert (r["state"], r["attempts"], r["error"]) == ("succeeded", 1, ""), r
            assert r["points_done"] == r["points_total"] == N_POINTS, r
            assert r["worker"], r

        t_results = time.monotonic()
        rows = hd.results(created["id"])
        _check_rows(rows, runs)
        page = http.get(f"/api/v1/studies/{created['id']}/points",
                        params={"limit": 5, "offset": 0})
        assert page.status_code == 200 and page.json()["count"] == N_RUNS * N_POINTS
        assert len(page.json()["data"]) == 5
        high = hd.results(created["id"], [f"mesh_frequency_hz>{FREQUENCIES_HZ[-2] + 1:.1f}"])
        assert len(high) == N_RUNS and {r["point_index"] for r in high} == {N_POINTS - 1}

        _check_tooth_history(hd, runs[0], rows)
        _check_exports(hd, http, study, rows, tmp)
        report.timings["results_s"] = time.monotonic() - t_results
    report.timings["total_s"] = time.monotonic() - t0
    return report
