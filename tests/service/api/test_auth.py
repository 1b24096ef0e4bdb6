"""Bearer tokens per project, stored hashed; a project never sees another's resources (404,
never 403); /health and /openapi.json are open."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from service.auth import hash_token
from service.db.models import Token
from service.db.session import write_session
from tests.kit.api import Api
from tests.kit.databases import row_counts
from tests.kit.factories import design_body, insert_results, ltca_csv

pytestmark = pytest.mark.integration

UNAUTHORIZED = {"detail": "missing or invalid bearer token"}


def test_requests_without_a_valid_token_are_401(api: Api) -> None:
    before = row_counts(api.settings)
    cases = [
        api.anon.get("/designs"),
        api.anon.post("/designs", json=design_body()),
        api.anon.get("/designs", headers={"Authorization": "Bearer not-a-token"}),
        api.anon.get("/designs", headers={"Authorization": f"Basic {api.tenant_a.token}"}),
        api.anon.get("/designs", headers={"Authorization": "Bearer "}),
        api.anon.get("/runs/00000000-0000-0000-0000-000000000000"),
    ]
    for r in cases:
        assert r.status_code == 401, r.request.url
        assert r.json() == UNAUTHORIZED
        assert r.headers["www-authenticate"] == "Bearer"
    assert row_counts(api.settings) == before


def test_tokens_are_stored_as_sha256_and_can_be_revoked(api: Api) -> None:
    with write_session(api.settings) as session:
        hashes = set(session.scalars(select(Token.token_hash)))
        assert hash_token(api.tenant_a.token) in hashes
        assert api.tenant_a.token not in hashes and len(hashes) == 2
        token = session.scalars(select(Token).where(
            Token.token_hash == hash_token(api.tenant_a.token))).one()
        token.revoked = True
    r = api.a.get("/designs")
    assert r.status_code == 401 and r.json() == UNAUTHORIZED


def test_health_and_openapi_are_open(api: Api) -> None:
    health = api.anon.get("http://testserver/health")
    assert health.status_code == 200
    body = health.json()
    assert body["status"] == "ok" and body["mode"] == "embedded"
    assert body["database"]["reachable"] is True
    assert body["database"]["dialect"] == api.settings.database.split(":")[0].split("+")[0]
    assert api.anon.get("http://testserver/openapi.json").status_code == 200


def test_another_project_gets_404_everywhere_and_sees_nothing(api: Api) -> None:
    design = api.a.post("/designs", json=design_body()).json()
    dataset = api.a.post(f"/designs/{design['id']}/ltca", content=ltca_csv(),
                         headers={"Content-Type": "text/csv"}).json()
    study_id, run_ids = insert_results(api.settings, api.tenant_a.project_id, design["id"],
                                       [[1e-6, 3e-6]])
    run = run_ids[0]
    before = row_counts(api.settings)
    not_found = {
        "design": [("GET", f"/designs/{design['id']}"),
                   ("GET", f"/designs/{design['id']}/ltca"),
                   ("POST", f"/designs/{design['id']}/ltca")],
        "LTCA dataset": [("GET", f"/ltca/{dataset['id']}"),
                         ("GET", f"/ltca/{dataset['id']}/mesh")],
        "study": [("GET", f"/studies/{study_id}/points"),
                  ("GET", f"/studies/{study_id}/runs"),
                  ("GET", f"/studies/{study_id}/export.parquet"),
                  ("GET", f"/studies/{study_id}/export.csv"),
                  ("GET", f"/studies/{study_id}/tooth-histories.parquet")],
        "run": [("GET", f"/runs/{run}"), ("GET", f"/runs/{run}/points"),
                ("GET", f"/runs/{run}/tooth-histories"),
                ("GET", f"/runs/{run}/tooth-history?point=0&pair=0"),
                ("GET", f"/runs/{run}/plots/frequency-response.png"),
                ("GET", f"/runs/{run}/plots/tooth-history.png?point=0&pair=0")],
    }
    if "/api/v1/studies" in api.a.app.openapi()["paths"]:  # type: ignore[attr-defined]
        not_found["study"] += [("GET", f"/studies/{study_id}"),
                               ("POST", f"/studies/{study_id}/cancel"),
                               ("POST", f"/studies/{study_id}/resubmit")]
        assert api.b.get("/studies").json() == {"data": [], "count": 0}
    for resource, requests in not_found.items():
        for method, url in requests:
            kwargs = {"content": ltca_csv(), "headers": {"Content-Type": "text/csv"}} if (
                url.endswith("/ltca") and method == "POST") else {}
            r = api.b.request(method, url, **kwargs)  # type: ignore[arg-type]
            assert r.status_code == 404, (method, url, r.text)
            assert r.json() == {"detail": f"{resource} not found"}, url
            assert api.a.request(method, url, **kwargs).status_code in (200, 201), url  # type: ignore[arg-type]
    assert api.b.get("/designs").json() == {"data": [], "count": 0}
    assert row_counts(api.settings)["ltca_datasets"] == before["ltca_datasets"]


def test_the_same_design_in_two_projects_is_two_resources(api: Api) -> None:
    a = api.a.post("/designs", json=design_body())
    b = api.b.post("/designs", json=design_body())
    assert a.status_code == b.status_code == 201
    assert a.json()["id"] != b.json()["id"]
    assert a.json()["content_hash"] == b.json()["content_hash"]
    assert api.a.get("/designs").json()["count"] == api.b.get("/designs").json()["count"] == 1
