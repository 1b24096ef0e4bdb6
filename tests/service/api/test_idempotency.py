"""Idempotency-Key on every creating POST (service.idempotency), on SQLite and PostgreSQL: a
replay answers 200 with the first body and adds no row; the key with another body or endpoint
is 409 naming it; bad keys are 422 at header.Idempotency-Key; a failed request leaves no
record; concurrent requests sharing a key make one resource, never another request's. And
durability requests are de-duplicated by content (service.durability.request)."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from service.db.models import DurabilityAnalysis, IdempotencyRecord, Run, Study
from service.db.session import write_session
from service.lifecycle import AnalysisState
from tests.kit.api import Api
from tests.kit.databases import count, row_counts
from tests.kit.factories import design_body, insert_results, ltca_csv

pytestmark = pytest.mark.integration

REUSED_BODY = ("Idempotency-Key was already used for POST {path} with a different body or "
               "query; use a new key for each request")
REUSED_ENDPOINT = ("Idempotency-Key was already used for another request (POST {path}); use "
                   "a new key for each request")
#: A study the durability routes accept: one succeeded NLTV run with tooth histories at
#: 1000 Hz (tests.kit.factories.insert_results) and a recorded torque.
NLTV_SPEC = {"name": "stored", "mesh": {"kind": "builtin"},
             "analysis": {"kind": "nltv", "record_cycles": 8,
                          "sweep": {"start_hz": 1000.0, "stop_hz": 2000.0, "n": 2}},
             "space": {"kind": "list", "parameters": {}}}


def _key(value: str) -> dict[str, str]:
    return {"Idempotency-Key": value}


def _design(api: Api) -> str:
    design_id: str = api.a.post("/designs", json=design_body()).json()["id"]
    return design_id


def _study_body(design_id: str, backlash: float = 1e-4) -> dict[str, Any]:
    return {"design_id": design_id, "spec": {
        "mesh": {"kind": "constant"}, "analysis": {"kind": "modes"},
        "space": {"kind": "list", "parameters": {"backlash": [backlash]}}}}


def _analysable(api: Api) -> tuple[str, str]:
    """(study id, run id) of a completed NLTV study of project A that durability accepts."""
    design_id = _design(api)
    study_id, (run_id,) = insert_results(api.settings, api.tenant_a.project_id, design_id,
                                         [[1e-6, 2e-6]])
    with write_session(api.settings) as session:
        session.execute(update(Study).where(Study.id == study_id).values(spec=NLTV_SPEC))
        session.execute(update(Run).where(Run.id == run_id).values(
            summary={"pinion_torque": 300.0}))
    return str(study_id), str(run_id)


def _replays(api: Api, path: str, key: str, codes: tuple[int, ...], **kwargs: Any
             ) -> dict[str, Any]:
    first = api.a.post(path, headers=_key(key), **kwargs)
    assert first.status_code in codes, first.text
    counts = row_counts(api.settings)
    again = api.a.post(path, headers=_key(key), **kwargs)
    assert again.status_code == 200, again.text
    assert again.json() == first.json()
    assert row_counts(api.settings) == counts  # nothing done twice, no second record
    body: dict[str, Any] = first.json()
    return body


def test_every_creating_post_replays_its_first_answer(api: Api) -> None:
    design = _replays(api, "/designs", "d-1", (201,), json=design_body(backlash=3e-4))
    first = api.a.post(f"/designs/{design['id']}/ltca", content=ltca_csv(),
                       headers={"Content-Type": "text/csv", **_key("l-1")})
    assert first.status_code == 201, first.text
    again = api.a.post(f"/designs/{design['id']}/ltca", content=ltca_csv(),
                       headers={"Content-Type": "text/csv", **_key("l-1")})
    assert again.status_code == 200 and again.json() == first.json()
    study = _replays(api, "/studies", "s-1", (201,), json=_study_body(design["id"]))
    resubmitted = _replays(api, f"/studies/{study['id']}/resubmit", "r-1", (200,))
    assert set(resubmitted) == {"resubmitted"}  # the replay re-sent nothing (same rows)
    cancelled = _replays(api, f"/studies/{study['id']}/cancel", "c-1", (200,))
    assert cancelled["state"] == "cancelled"
    study_id, run_id = _analysable(api)
    run_analysis = _replays(api, f"/runs/{run_id}/durability", "rd-1", (202,), json={})
    assert run_analysis["run_id"] == run_id and run_analysis["scope"] == "run"
    study_analysis = _replays(api, f"/studies/{study_id}/durability", "sd-1", (202,))
    assert study_analysis["scope"] == "study"
    assert count(api.settings, IdempotencyRecord) == 7
    assert count(api.settings, DurabilityAnalysis) == 2


def test_a_key_reused_for_another_body_or_endpoint_is_409(api: Api) -> None:
    design_id = _design(api)
    body = _study_body(design_id)
    assert api.a.post("/studies", json=body, headers=_key("k")).status_code == 201
    before = row_counts(api.settings)
    other = api.a.post("/studies", json=_study_body(design_id, 2e-4), headers=_key("k"))
    assert other.status_code == 409
    assert other.json() == {"detail": REUSED_BODY.format(path="/api/v1/studies")}
    elsewhere = api.a.post("/designs", json=design_body(), headers=_key("k"))
    assert elsewhere.status_code == 409
    assert elsewhere.json() == {"detail": REUSED_ENDPOINT.format(path="/api/v1/studies")}
    study_id = api.a.get("/studies").json()["data"][0]["id"]
    cancel = api.a.post(f"/studies/{study_id}/cancel", headers=_key("k"))
    assert cancel.status_code == 409 and "another request" in cancel.json()["detail"]
    assert row_counts(api.settings) == before  # nothing written, the study not cancelled
    assert api.a.get(f"/studies/{study_id}").json()["cancel_requested"] is False
    # the same body under another spelling (key order, defaults written out) is a replay
    spelled = {"spec": {**body["spec"], "name": ""}, "design_id": design_id}
    assert api.a.post("/studies", json=spelled, headers=_key("k")).status_code == 200
    # keys are per project
    b_design = api.b.post("/designs", json=design_body()).json()["id"]
    assert api.b.post("/studies", json=_study_body(b_design), headers=_key("k")
                      ).status_code == 201


@pytest.mark.parametrize("key", ["", "x" * 201, "tab\there", b"caf\xe9"],
                         ids=["empty", "201-chars", "control", "non-ascii"])
def test_bad_keys_are_422_naming_the_header(api: Api, key: str | bytes) -> None:
    design_id = _design(api)
    before = row_counts(api.settings)
    r = api.a.post("/studies", json=_study_body(design_id), headers={"Idempotency-Key": key})
    assert r.status_code == 422, r.text
    (problem,) = r.json()["detail"]
    assert problem["loc"] == "header.Idempotency-Key"
    assert problem["msg"].startswith("must be 1 to 200 printable ASCII characters")
    assert row_counts(api.settings) == before
    longest = api.a.post("/studies", json=_study_body(design_id),
                         headers=_key("~ " + "k" * 198))
    assert longest.status_code == 201, longest.text


def test_a_failed_request_leaves_no_record_and_its_key_stays_free(api: Api) -> None:
    design_id = _design(api)
    bad = _study_body(design_id, -1.0)  # an invalid variant: 422
    assert api.a.post("/studies", json=bad, headers=_key("retry-me")).status_code == 422
    missing = api.a.post("/studies", json=_study_body(str(uuid.uuid4())),
                         headers=_key("retry-me"))
    assert missing.status_code == 404
    assert count(api.settings, IdempotencyRecord) == 0
    ok = api.a.post("/studies", json=_study_body(design_id), headers=_key("retry-me"))
    assert ok.status_code == 201
    assert count(api.settings, IdempotencyRecord) == 1


def _concurrently(api: Api, n: int, call: Callable[[TestClient, int], httpx.Response]
                  ) -> list[httpx.Response]:
    """``call(client, i)`` from ``n`` threads at once, each with a client of its own."""
    barrier = threading.Barrier(n)

    def one(i: int) -> httpx.Response:
        with TestClient(api.a.app, base_url=str(api.a.base_url),
                        headers=dict(api.a.headers)) as client:
            barrier.wait(timeout=30)
            return call(client, i)

    with ThreadPoolExecutor(max_workers=n) as pool:
        return list(pool.map(one, range(n)))


def test_concurrent_posts_sharing_a_key_make_one_study(api: Api) -> None:
    """Two bodies race under one key: one study; those with its body replay it (200), the
    others get 409, and nobody gets 201 with a study it did not ask for."""
    design_id = _design(api)
    bodies = [_study_body(design_id, 1e-4), _study_body(design_id, 2e-4)]
    results = _concurrently(api, 8, lambda c, i: c.post(
        "/studies", json=bodies[i % 2], headers=_key("race")))
    assert [r.status_code for r in results].count(201) == 1, [r.text for r in results]
    (winner,) = [i for i, r in enumerate(results) if r.status_code == 201]
    study_id = results[winner].json()["id"]
    for i, r in enumerate(results):
        if i % 2 == winner % 2:
            assert r.status_code in (200, 201) and r.json()["id"] == study_id, r.text
        else:
            assert r.status_code == 409, r.text
            assert r.json() == {"detail": REUSED_BODY.format(path="/api/v1/studies")}
    assert count(api.settings, Study) == 1 and count(api.settings, IdempotencyRecord) == 1
    stored = api.a.get(f"/studies/{study_id}").json()
    assert stored["spec"]["space"]["parameters"] == bodies[winner % 2]["spec"]["space"][
        "parameters"]


def test_durability_requests_are_deduplicated_by_content(api: Api) -> None:
    study_id, run_id = _analysable(api)
    path = f"/runs/{run_id}/durability"
    first = api.a.post(path, json={})
    assert first.status_code == 202, first.text
    analysis_id = first.json()["id"]
    # no body, {} and the defaults written out are one request: the same analysis, 200
    defaults = {"block_duration_s": 3600.0, "miner_variants": ["elementary", "haibach"],
                "residue": "half"}
    for again in (api.a.post(path), api.a.post(path, json=defaults)):
        assert again.status_code == 200, again.text
        assert again.json() == first.json()
        assert again.headers["location"] == f"/api/v1/durability/{analysis_id}"
    assert count(api.settings, DurabilityAnalysis) == 1
    other = api.a.post(path, json={"required_life_h": 1000.0})
    assert other.status_code == 202 and other.json()["id"] != analysis_id
    study_scope = api.a.post(f"/studies/{study_id}/durability", json={})
    assert study_scope.status_code == 202  # another target: another analysis
    assert count(api.settings, DurabilityAnalysis) == 3
    # a succeeded analysis is reused too; a failed one may be requested again
    with write_session(api.settings) as session:
        session.execute(update(DurabilityAnalysis).where(
            DurabilityAnalysis.id == uuid.UUID(analysis_id)).values(
            state=AnalysisState.succeeded))
    assert api.a.post(path, json={}).json()["id"] == analysis_id
    with write_session(api.settings) as session:
        session.execute(update(DurabilityAnalysis).where(
            DurabilityAnalysis.id == uuid.UUID(analysis_id)).values(
            state=AnalysisState.failed, error="boom"))
    renewed = api.a.post(path, json={})
    assert renewed.status_code == 202 and renewed.json()["id"] != analysis_id
    assert count(api.settings, DurabilityAnalysis) == 4
    assert api.a.post(path, json={}).json()["id"] == renewed.json()["id"]


def test_concurrent_equal_durability_requests_queue_one_analysis(api: Api) -> None:
    _, run_id = _analysable(api)
    results = _concurrently(api, 6, lambda c, i: c.post(f"/runs/{run_id}/durability",
                                                        json={}))
    assert sorted(r.status_code for r in results) == [200] * 5 + [202]
    assert len({r.json()["id"] for r in results}) == 1
    assert count(api.settings, DurabilityAnalysis) == 1


#: Every POST that creates work or resources, by operation id.
CREATING = {"designs-create_design", "ltca-upload_ltca", "studies-create_study",
            "studies-cancel", "studies-resubmit", "durability-create_run_durability",
            "durability-create_study_durability"}


def test_the_openapi_document_declares_the_key_the_replay_and_the_conflict(api: Api) -> None:
    spec = api.a.app.openapi()  # type: ignore[attr-defined]
    posts = {op["operationId"]: op for item in spec["paths"].values()
             for method, op in item.items() if method == "post"}
    assert CREATING <= set(posts)
    for name in CREATING:
        op = posts[name]
        (header,) = [p for p in op["parameters"] if p["name"] == "Idempotency-Key"]
        assert header["in"] == "header" and not header["required"]
        assert "200" in op["responses"] and "replay" in op["responses"]["200"]["description"]
        assert "Idempotency-Key" in op["responses"]["409"]["description"]
