"""Derived studies (``POST /studies/{id}/derive``) on the embedded pool, on SQLite and
PostgreSQL: a JSON patch of the parent's spec, ``parent_id`` recorded, unchanged runs reused
(``reused_from``, equal points), changed ones computed; bad patches and patched specs answer
422 naming the operation or the field; another project's study is 404; Idempotency-Key
replays; reuse never crosses projects."""

from __future__ import annotations

from typing import Any

import pytest

from tests.kit.api import Api
from tests.kit.factories import design_body
from tests.kit.waits import wait_for_state
from tests.service.web.test_web_pages import _browser, _sign_in

pytestmark = pytest.mark.integration

TORQUE = "operating.pinion_torque"
PARENT: dict[str, Any] = {
    "name": "parent", "mesh": {"kind": "constant"},
    "analysis": {"kind": "lti", "sweep": {"start_hz": 800.0, "stop_hz": 2400.0, "n": 3}},
    "space": {"kind": "list", "parameters": {TORQUE: [100.0, 200.0]}}}
ENDED = ("completed", "failed", "cancelled")
TIMEOUT_S = 60.0



def _finished(client: Any, spec: dict[str, Any]) -> str:
    design = client.post("/designs", json=design_body()).json()
    created = client.post("/studies", json={"design_id": design["id"], "spec": spec})
    assert created.status_code == 201, created.json()
    study_id: str = created.json()["id"]
    assert wait_for_state(client, f"/studies/{study_id}", ENDED, TIMEOUT_S)["state"] == \
        "completed"
    return study_id


def _runs(client: Any, study_id: str) -> list[dict[str, Any]]:
    runs: list[dict[str, Any]] = client.get(f"/studies/{study_id}/runs").json()["data"]
    return runs


def _points(client: Any, run_id: str) -> list[dict[str, Any]]:
    rows = client.get(f"/runs/{run_id}/points").json()["data"]
    assert all(row.pop("run_id") == run_id for row in rows)
    return list(rows)


def test_a_derived_study_recomputes_only_the_changed_runs(pool: Api) -> None:
    api = pool
    parent = _finished(api.a, PARENT)
    patch = [{"op": "replace", "path": f"/space/parameters/{TORQUE}", "value": [100.0, 300.0]}]
    created = api.a.post(f"/studies/{parent}/derive", json={"patch": patch, "name": "child"},
                         headers={"Idempotency-Key": "derive-1"})
    assert created.status_code == 201, created.json()
    child = created.json()
    assert child["parent_id"] == parent and child["n_runs"] == 2
    replay = api.a.post(f"/studies/{parent}/derive", json={"patch": patch, "name": "child"},
                        headers={"Idempotency-Key": "derive-1"})
    assert replay.status_code == 200 and replay.json()["id"] == child["id"]
    done = wait_for_state(api.a, f"/studies/{child['id']}", ENDED, TIMEOUT_S)
    assert done["state"] == "completed" and done["parent_id"] == parent
    assert done["name"] == "child" and done["spec"]["space"]["parameters"][TORQUE] == [100, 300]
    (p100, p200), (c100, c300) = _runs(api.a, parent), _runs(api.a, child["id"])
    assert c100["reused_from"] == p100["id"] and c100["attempts"] == 0
    assert c100["content_key"] == p100["content_key"] and len(c100["content_key"]) == 64
    assert _points(api.a, c100["id"]) == _points(api.a, p100["id"])
    assert c100["summary"] == p100["summary"]
    assert c300["reused_from"] is None and c300["attempts"] == 1
    assert c300["content_key"] not in (p100["content_key"], p200["content_key"])
    assert len(_points(api.a, c300["id"])) == 3
    assert api.a.get(f"/runs/{c100['id']}").json()["reused_from"] == p100["id"]
    assert api.a.get(f"/studies/{parent}").json()["parent_id"] is None
    with _browser(api) as browser:  # the study page's provenance says so too
        _sign_in(browser, api.tenant_a.token)
        page = browser.get(f"/ui/studies/{child['id']}").text
    assert f"<th>derived from</th><td><code>{parent}</code>" in page
    assert f"<code>1 of 2: run 0 ← {p100['id']}</code>" in page


def test_reuse_false_in_the_patch_recomputes_and_other_projects_never_reuse(pool: Api) -> None:
    api = pool
    parent = _finished(api.a, PARENT)
    forced = api.a.post(f"/studies/{parent}/derive", json={"patch": [
        {"op": "add", "path": "/reuse", "value": False}]})
    assert forced.status_code == 201, forced.json()
    assert wait_for_state(api.a, f"/studies/{forced.json()['id']}", ENDED,
                          TIMEOUT_S)["state"] == "completed"
    assert [r["reused_from"] for r in _runs(api.a, forced.json()["id"])] == [None, None]
    elsewhere = _finished(api.b, PARENT)  # project B, the same design and spec
    keys = [r["content_key"] for r in _runs(api.a, parent)]
    assert [r["content_key"] for r in _runs(api.b, elsewhere)] == keys
    assert [(r["reused_from"], r["attempts"]) for r in _runs(api.b, elsewhere)] == [(None, 1)] * 2


def test_bad_patches_answer_422_naming_the_operation_or_field_and_404_elsewhere(
        pool: Api) -> None:
    api = pool
    parent = _finished(api.a, PARENT)

    def derive(patch: list[dict[str, Any]], client: Any = api.a) -> Any:
        return client.post(f"/studies/{parent}/derive", json={"patch": patch})

    missing = derive([{"op": "add", "path": "/reuse", "value": True},
                      {"op": "replace", "path": "/space/parameters/backlash", "value": [1e-4]}])
    assert missing.status_code == 422
    (problem,) = missing.json()["detail"]
    assert problem["loc"] == "patch.1 (replace /space/parameters/backlash)"
    assert "backlash" in problem["msg"]
    failed_test = derive([{"op": "test", "path": "/name", "value": "other"}])
    assert failed_test.status_code == 422
    assert failed_test.json()["detail"][0]["loc"] == "patch.0 (test /name)"
    unknown_op = derive([{"op": "frobnicate", "path": "/name"}])
    assert unknown_op.status_code == 422
    assert unknown_op.json()["detail"][0]["loc"] == "patch.0 (frobnicate /name)"
    invalid = derive([{"op": "replace", "path": "/analysis/sweep/n", "value": 0}])
    assert invalid.status_code == 422
    assert invalid.json()["detail"][0]["loc"] == "spec.analysis.sweep.n"
    bad_variant = derive([{"op": "add", "path": "/space/parameters/no.such_field",
                           "value": [1.0]}])
    assert bad_variant.status_code == 422
    (problem,) = bad_variant.json()["detail"]  # as a submission of that spec answers
    assert problem["loc"] == "spec.space.parameters"
    assert "'no.such_field': unknown field 'no'" in problem["msg"]
    assert derive([], client=api.b).status_code == 404
    assert derive([], client=api.b).json()["detail"] == "study not found"
    assert len(api.a.get("/studies").json()["data"]) == 1  # nothing was created
