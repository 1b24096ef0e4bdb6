"""Study endpoints over service.studies: submission (with Idempotency-Key), progress, runs,
cancellation, resubmission, and rejected specs that leave no row behind. Nothing executes
here (no pool is started in-process); execution is covered by the client/server test."""

from __future__ import annotations

from typing import Any

import pytest
from sqlalchemy import update

from service.db.models import Run, Study
from service.db.session import write_session
from tests.kit.api import Api
from tests.kit.databases import row_counts
from tests.kit.factories import design_body, ltca_csv

pytestmark = pytest.mark.integration

REUSED_KEY = {"detail": "Idempotency-Key was already used for POST /api/v1/studies with a "
                        "different body or query; use a new key for each request"}


def _spec(**space: Any) -> dict[str, Any]:
    return {"name": "backlash sweep", "mesh": {"kind": "constant"},
            "analysis": {"kind": "modes"},
            "space": space or {"kind": "grid", "parameters": {"backlash": [1e-4, 2e-4, 3e-4]}}}


def _design(api: Api) -> str:
    design_id: str = api.a.post("/designs", json=design_body()).json()["id"]
    return design_id


def test_submit_expands_into_runs_and_reports_progress(api: Api) -> None:
    design_id = _design(api)
    r = api.a.post("/studies", json={"design_id": design_id, "spec": _spec()})
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["n_runs"] == 3 and created["state"] == "queued"
    study = api.a.get(f"/studies/{created['id']}").json()  # readable at once: committed
    assert study["name"] == "backlash sweep" and study["design_id"] == design_id
    assert study["progress"]["queued"] == 3 and study["progress"]["succeeded"] == 0
    assert study["spec"]["space"]["parameters"] == {"backlash": [1e-4, 2e-4, 3e-4]}
    runs = api.a.get(f"/studies/{created['id']}/runs").json()
    assert [r["parameters"] for r in runs["data"]] == [
        {"backlash": 1e-4}, {"backlash": 2e-4}, {"backlash": 3e-4}]
    assert all(r["state"] == "queued" for r in runs["data"])
    listed = api.a.get("/studies").json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == created["id"]
    counts = row_counts(api.settings)
    assert counts["studies"] == 1 and counts["runs"] == 3 and counts["outbox"] == 3


def test_idempotency_key_replays_and_refuses_a_different_body(api: Api) -> None:
    design_id = _design(api)
    body = {"design_id": design_id, "spec": _spec()}
    key = {"Idempotency-Key": "submit-42"}
    first = api.a.post("/studies", json=body, headers=key)
    assert first.status_code == 201
    replay = api.a.post("/studies", json=body, headers=key)
    assert replay.status_code == 200 and replay.json() == first.json()
    counts = row_counts(api.settings)
    other = api.a.post("/studies", json={**body, "spec": _spec(
        kind="list", parameters={"backlash": [5e-4]})}, headers=key)
    assert other.status_code == 409 and other.json() == REUSED_KEY
    assert row_counts(api.settings) == counts
    assert api.b.post("/studies", json={"design_id": api.b.post(
        "/designs", json=design_body()).json()["id"], "spec": _spec()},
        headers=key).status_code == 201  # keys are per project


def test_a_drawn_seed_does_not_break_the_replay(api: Api) -> None:
    design_id = _design(api)
    spec = _spec(kind="lhs", n=4, parameters={"backlash": {"low": 1e-4, "high": 3e-4}})
    key = {"Idempotency-Key": "lhs-1"}
    first = api.a.post("/studies", json={"design_id": design_id, "spec": spec}, headers=key)
    assert first.status_code == 201 and first.json()["n_runs"] == 4
    again = api.a.post("/studies", json={"design_id": design_id, "spec": spec}, headers=key)
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"]


def test_specs_that_do_not_fit_are_422_naming_the_field(api: Api) -> None:
    design_id = _design(api)
    b_design = api.b.post("/designs", json=design_body()).json()["id"]
    b_dataset = api.b.post(f"/designs/{b_design}/ltca", content=ltca_csv(),
                           headers={"Content-Type": "text/csv"}).json()["id"]
    before = row_counts(api.settings)
    extra = api.a.post("/studies", json={"design_id": design_id,
                                         "spec": {**_spec(), "colour": "red"}})
    assert extra.status_code == 422
    assert extra.json()["detail"] == [{"loc": "spec.colour",
                                       "msg": "Extra inputs are not permitted"}]
    foreign = api.a.post("/studies", json={"design_id": design_id, "spec": {
        **_spec(), "mesh": {"kind": "ltca", "ltca_dataset_id": b_dataset}}})
    assert foreign.status_code == 422
    assert foreign.json()["detail"] == [{
        "loc": "spec.mesh.ltca_dataset_id",
        "msg": f"no LTCA dataset {b_dataset} in this project"}]
    variant = api.a.post("/studies", json={"design_id": design_id, "spec": _spec(
        kind="list", parameters={"backlash": [1e-4, -1.0]})})
    assert variant.status_code == 422
    assert variant.json()["detail"][0]["loc"].startswith("spec.space (run 1: backlash=-1)")
    assert "backlash" in variant.json()["detail"][0]["msg"]
    missing = api.a.post("/studies", json={"design_id": b_design, "spec": _spec()})
    assert missing.status_code == 404 and missing.json() == {"detail": "design not found"}
    assert row_counts(api.settings) == before


def test_cancel_and_resubmit(api: Api) -> None:
    design_id = _design(api)
    study_id = api.a.post("/studies", json={"design_id": design_id, "spec": _spec()}
                          ).json()["id"]
    with write_session(api.settings) as session:  # as a worker would record a failure
        session.execute(update(Run).where(Run.index == 0).values(state="failed", error="x"))
        session.execute(update(Run).where(Run.index > 0).values(state="succeeded"))
        session.execute(update(Study).values(state="failed"))
    r = api.a.post(f"/studies/{study_id}/resubmit")
    assert r.status_code == 200 and r.json() == {"resubmitted": 1}
    study = api.a.get(f"/studies/{study_id}").json()
    assert study["state"] == "running" and study["progress"]["queued"] == 1
    failed = api.a.get(f"/studies/{study_id}/runs", params={"state": "failed"}).json()
    assert failed["count"] == 0
    cancelled = api.a.post(f"/studies/{study_id}/cancel")
    assert cancelled.status_code == 200
    body = cancelled.json()
    assert body["cancel_requested"] is True and body["progress"]["cancelled"] == 1
    assert body["state"] == "cancelled"
    assert api.a.post(f"/studies/{study_id}/resubmit").json() == {"resubmitted": 0}
