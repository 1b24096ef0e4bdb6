"""The request examples of the served OpenAPI document work as Swagger UI's "Try it out" sends
them: every JSON request body documents examples, and each one, posted as it stands (a study's
``design_id`` replaced by the design created from the design example, as its description
says), answers 2xx. Every study example runs to completion on the embedded pool, every run
succeeding, and the durability examples, posted for the study example 'torque-sweep' and one
of its runs, succeed. The LTCA upload's provenance examples are posted with a built-in LTCA
file of the reference design."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.schemas.examples import DESIGN_ID_PLACEHOLDER
from tests.kit.api import Api
from tests.kit.factories import ltca_csv
from tests.kit.waits import wait_for_state
from worker.embedded import start_embedded_pool, stop_embedded_pool

pytestmark = pytest.mark.integration

OPENAPI = "http://testserver/openapi.json"
TIMEOUT_S = 120.0
#: The operations of this API that take a JSON body, with the example names they must offer.
BODY_EXAMPLES = {
    "/api/v1/designs": {"reference"},
    "/api/v1/studies": {"torque-sweep", "damping-lhs", "modes", "saltelli"},
    "/api/v1/studies/{study_id}/derive": {"more-torques", "another-backlash"},
    "/api/v1/studies/{study_id}/durability": {"defaults", "duty-cycle", "miner-and-wear"},
    "/api/v1/runs/{run_id}/durability": {"defaults", "duty-cycle", "miner-and-wear"},
}


def _document(client: TestClient) -> dict[str, Any]:
    doc: dict[str, Any] = client.get(OPENAPI).json()
    return doc


def _examples(doc: dict[str, Any], path: str) -> dict[str, dict[str, Any]]:
    body = doc["paths"][path]["post"]["requestBody"]["content"]["application/json"]
    examples: dict[str, dict[str, Any]] = body["examples"]
    return examples


def _with_design(example: dict[str, Any], design_id: str) -> dict[str, Any]:
    value = dict(example["value"])
    assert value["design_id"] == DESIGN_ID_PLACEHOLDER, example["summary"]
    assert "Replace `design_id`" in example["description"], example["summary"]
    value["design_id"] = design_id
    return value


def _design_id(api: Api, doc: dict[str, Any]) -> str:
    created = api.a.post("/designs", json=_examples(doc, "/api/v1/designs")["reference"]["value"])
    assert created.status_code == 201, created.json()
    design_id: str = created.json()["id"]
    return design_id


def _wait(client: TestClient, path: str, done: tuple[str, ...]) -> dict[str, Any]:
    return wait_for_state(client, path, done, TIMEOUT_S, poll=0.1)


def test_every_json_request_body_documents_examples(api: Api) -> None:
    doc = _document(api.anon)
    with_json_body = {
        path for path, item in doc["paths"].items() for method, op in item.items()
        if method in ("post", "put", "patch")
        and "application/json" in op.get("requestBody", {}).get("content", {})
        and path != "/api/v1/designs/{design_id}/ltca"}  # a file: its query fields have them
    assert with_json_body == set(BODY_EXAMPLES)
    for path, names in BODY_EXAMPLES.items():
        examples = _examples(doc, path)
        assert set(examples) == names, path
        for name, example in examples.items():
            assert example["summary"] and "value" in example, (path, name)


def test_design_study_and_ltca_examples_are_accepted(api: Api) -> None:
    doc = _document(api.anon)
    design_id = _design_id(api, doc)
    for name, example in _examples(doc, "/api/v1/studies").items():
        created = api.a.post("/studies", json=_with_design(example, design_id))
        assert created.status_code == 201, (name, created.json())
        assert created.json()["state"] == "queued", name
    upload = doc["paths"]["/api/v1/designs/{design_id}/ltca"]["post"]
    params = {p["name"]: next(iter(p["examples"].values()))["value"]
              for p in upload["parameters"] if p["in"] == "query"}
    assert set(params) == {"source_tool", "source_version", "notes"}
    stored = api.a.post(f"/designs/{design_id}/ltca", params=params,
                        files={"file": ("reference.csv", ltca_csv(), "text/csv")})
    assert stored.status_code == 201, stored.json()
    assert {k: stored.json()[k] for k in params} == params


@pytest.fixture()
def pool(api: Api) -> Iterator[Api]:
    """The API with the embedded worker pool running."""
    start_embedded_pool(api.settings)
    yield api
    stop_embedded_pool()


@pytest.mark.parametrize("database", ["sqlite"], indirect=True)
def test_study_examples_complete_and_durability_examples_succeed_on_one(pool: Api) -> None:
    api = pool
    doc = _document(api.anon)
    design_id = _design_id(api, doc)
    studies = {}
    for name, example in _examples(doc, "/api/v1/studies").items():
        created = api.a.post("/studies", json=_with_design(example, design_id))
        assert created.status_code == 201, (name, created.json())
        studies[name] = created.json()["id"]
    for name, study_id in studies.items():
        finished = _wait(api.a, f"/studies/{study_id}", ("completed", "failed", "cancelled"))
        runs = api.a.get(f"/studies/{study_id}/runs").json()["data"]
        assert finished["state"] == "completed", (name, runs)
        assert {r["state"] for r in runs} == {"succeeded"}, (name, runs)
    study_id = studies["torque-sweep"]
    for name, example in _examples(doc, "/api/v1/studies/{study_id}/derive").items():
        derived = api.a.post(f"/studies/{study_id}/derive", json=example["value"])
        assert derived.status_code == 201, (name, derived.json())
        finished = _wait(api.a, f"/studies/{derived.json()['id']}",
                         ("completed", "failed", "cancelled"))
        assert finished["state"] == "completed" and finished["parent_id"] == study_id, name
    run_id = api.a.get(f"/studies/{study_id}/runs").json()["data"][0]["id"]
    analyses = []
    targets = {"/api/v1/studies/{study_id}/durability": f"/studies/{study_id}/durability",
               "/api/v1/runs/{run_id}/durability": f"/runs/{run_id}/durability"}
    for documented, target in targets.items():
        for name, example in _examples(doc, documented).items():
            queued = api.a.post(target, json=example["value"])
            assert queued.status_code == 202, (target, name, queued.json())
            analyses.append((target, name, queued.json()["id"]))
    for target, name, analysis_id in analyses:
        done = _wait(api.a, f"/durability/{analysis_id}", ("succeeded", "failed"))
        assert done["state"] == "succeeded", (target, name, done["error"])
