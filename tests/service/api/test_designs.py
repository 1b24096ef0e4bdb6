"""Designs: creation, canonical-hash idempotency (also under concurrency), list, get, and
rejections that name the field and leave no row behind."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import pytest
from fastapi.testclient import TestClient

from service.repository import canonical_design_json, design_hash
from solver.reference import reference_design
from tests.kit.api import Api
from tests.kit.databases import row_counts
from tests.kit.factories import design_body

pytestmark = pytest.mark.integration


def test_create_then_repost_returns_the_same_resource(api: Api) -> None:
    first = api.a.post("/designs", json=design_body())
    assert first.status_code == 201, first.text
    again = api.a.post("/designs", json=design_body())
    assert again.status_code == 200
    assert again.json()["id"] == first.json()["id"]
    body = first.json()
    assert body["content_hash"] == design_hash(reference_design())
    assert body["name"] == reference_design().name
    assert body["body"]["damping"]["model"] == "element"  # defaults filled in (canonical form)
    assert row_counts(api.settings)["designs"] == 1


def test_the_hash_is_canonical_not_textual(api: Api) -> None:
    """Key order, integer-valued floats written as ints, and defaults written out explicitly
    all describe the same design."""
    plain = design_body()
    reordered = dict(reversed(list(plain.items())))
    reordered["backlash"] = plain["backlash"]
    reordered["damping"] = {"model": "element", "support_ratio": 0.03, "shaft_ratio": 0.03,
                            "mesh_ratio": 0.03, "modal_ratio": None}
    reordered["operating"] = {**plain["operating"], "pinion_torque": 300}
    ids = {api.a.post("/designs", json=b).json()["id"] for b in (plain, reordered)}
    assert len(ids) == 1
    text = canonical_design_json(reference_design())
    assert '"pinion_torque":300.0' in text and '": ' not in text


def test_a_changed_design_is_a_new_resource(api: Api) -> None:
    a = api.a.post("/designs", json=design_body()).json()
    b = api.a.post("/designs", json=design_body(backlash=2e-4))
    assert b.status_code == 201
    assert b.json()["id"] != a["id"] and b.json()["content_hash"] != a["content_hash"]


def test_concurrent_posts_of_one_design_make_one_row(api: Api) -> None:
    def post(_: int) -> tuple[int, str]:
        with TestClient(api.a.app, base_url=str(api.a.base_url),
                        headers=dict(api.a.headers)) as client:
            r = client.post("/designs", json=design_body())
            return r.status_code, r.json()["id"]

    with ThreadPoolExecutor(max_workers=6) as pool:
        results = list(pool.map(post, range(6)))
    assert sorted(code for code, _ in results) == [200] * 5 + [201]
    assert len({i for _, i in results}) == 1
    assert row_counts(api.settings)["designs"] == 1


def test_list_and_get(api: Api) -> None:
    ids = [api.a.post("/designs", json=design_body(backlash=b)).json()["id"]
           for b in (1e-4, 2e-4, 3e-4)]
    page = api.a.get("/designs", params={"limit": 2}).json()
    assert page["count"] == 3 and len(page["data"]) == 2
    rest = api.a.get("/designs", params={"limit": 2, "offset": 2}).json()
    assert {d["id"] for d in page["data"] + rest["data"]} == set(ids)
    got = api.a.get(f"/designs/{ids[1]}")
    assert got.status_code == 200 and got.json()["body"]["backlash"] == 2e-4


def test_invalid_design_is_422_naming_the_field_and_writes_nothing(api: Api) -> None:
    api.a.post("/designs", json=design_body())
    before = row_counts(api.settings)
    body = design_body()
    body["bodies"]["pinion"]["mass"] = -1.0
    r = api.a.post("/designs", json=body)
    assert r.status_code == 422
    assert r.json()["detail"] == [{"loc": "bodies.pinion.mass",
                                   "msg": "Input should be greater than 0"}]
    assert row_counts(api.settings) == before


def test_every_problem_is_listed_with_its_path(api: Api) -> None:
    body = design_body(colour="red")
    body["teeth"]["pinion"] = 2
    body["supports"]["gear"]["stiffness"] = [1.0, 2.0]
    del body["backlash"]
    r = api.a.post("/designs", json=body)
    assert r.status_code == 422
    locs = [p["loc"] for p in r.json()["detail"]]
    assert "teeth.pinion" in locs and "backlash" in locs and "colour" in locs
    assert any(loc.startswith("supports.gear.stiffness") for loc in locs)
    assert {"loc": "colour", "msg": "Extra inputs are not permitted"} in r.json()["detail"]


def test_model_level_rule_and_malformed_json(api: Api) -> None:
    body = design_body()
    body["teeth"] = {"pinion": 41, "gear": 11}
    r = api.a.post("/designs", json=body)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == "(root)"
    assert "teeth.gear (11) must not be smaller than teeth.pinion (41)" in r.json()[
        "detail"][0]["msg"]
    bad = api.a.post("/designs", content=b"{not json", headers={
        "Content-Type": "application/json"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"].startswith("body")
    assert row_counts(api.settings)["designs"] == 0


def test_unknown_and_malformed_ids(api: Api) -> None:
    r = api.a.get("/designs/00000000-0000-0000-0000-000000000000")
    assert r.status_code == 404 and r.json() == {"detail": "design not found"}
    bad = api.a.get("/designs/not-a-uuid")
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == "path.design_id"
    assert api.a.get("/designs", params={"limit": 0}).json()["detail"][0]["loc"] == "query.limit"
