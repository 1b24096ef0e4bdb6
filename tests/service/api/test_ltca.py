"""LTCA uploads (raw CSV/JSON and multipart), provenance, dedupe, located validation errors,
the size limit, and the mesh parameters endpoint with its cache."""

from __future__ import annotations

import json
from typing import Any

import anyio
import pytest

from service.api.middleware import MULTIPART_ALLOWANCE
from tests.kit.api import Api
from tests.kit.databases import UPLOAD_LIMIT, row_counts
from tests.kit.factories import design_body, ltca_csv, ltca_json

pytestmark = pytest.mark.integration

CSV = {"Content-Type": "text/csv"}
TOO_LARGE = {"detail": f"upload too large: the limit is {UPLOAD_LIMIT} bytes"}


def _design(api: Api) -> str:
    r = api.a.post("/designs", json=design_body())
    assert r.status_code == 201
    design_id: str = r.json()["id"]
    return design_id


def _corrupt(text: str, line: int, column: str, value: str) -> str:
    """``text`` with ``column`` of physical line ``line`` (1-based) set to ``value``."""
    lines = text.splitlines()
    header = next(x for x in lines if not x.startswith("#")).split(",")
    fields = lines[line - 1].split(",")
    fields[header.index(column)] = value
    lines[line - 1] = ",".join(fields)
    return "\n".join(lines) + "\n"


def test_csv_upload_summary_provenance_and_dedupe(api: Api) -> None:
    design_id = _design(api)
    r = api.a.post(f"/designs/{design_id}/ltca", content=ltca_csv(), headers=CSV,
                   params={"source_tool": "RIKOR", "source_version": "12.1", "notes": "n=24"})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["design_id"] == design_id and body["file_format"] == "csv"
    assert (body["source_tool"], body["source_version"], body["notes"]) == (
        "RIKOR", "12.1", "n=24")
    assert body["size_bytes"] == len(ltca_csv().encode())
    summary = body["summary"]
    assert summary["torques"] == [300.0] and summary["n_roll"] == [24]
    assert summary["cells"] == summary["load_cases"][0]["cells"] > 0
    assert summary["pairs"] == sorted(summary["pairs"]) and len(summary["pairs"]) >= 2
    again = api.a.post(f"/designs/{design_id}/ltca", content=ltca_csv(), headers=CSV)
    assert again.status_code == 200 and again.json()["id"] == body["id"]
    assert api.a.get(f"/ltca/{body['id']}").json() == body
    listed = api.a.get(f"/designs/{design_id}/ltca").json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == body["id"]
    counts = row_counts(api.settings)
    assert counts["ltca_datasets"] == 1 and counts["array_blobs"] == 1


def test_provenance_defaults_to_the_file_and_json_and_multipart_work(api: Api) -> None:
    design_id = _design(api)
    r = api.a.post(f"/designs/{design_id}/ltca", content=ltca_json(),
                   headers={"Content-Type": "application/json"})
    assert r.status_code == 201, r.text
    assert r.json()["file_format"] == "json"
    assert r.json()["source_tool"] == "hypodyn-builtin-ltca"
    multi = api.a.post(f"/designs/{design_id}/ltca",
                       files={"file": ("case.csv", ltca_csv((300.0, 330.0)), "text/csv")})
    assert multi.status_code == 201, multi.text
    assert multi.json()["summary"]["torques"] == [300.0, 330.0]
    sniffed = api.a.post(f"/designs/{design_id}/ltca", files={
        "file": ("upload", ltca_json((250.0,)), "application/octet-stream")})
    assert sniffed.status_code == 201 and sniffed.json()["file_format"] == "json"


def test_invalid_ltca_lists_every_problem_with_its_row_and_column(api: Api) -> None:
    design_id = _design(api)
    before = row_counts(api.settings)
    text = _corrupt(_corrupt(ltca_csv(), 12, "nx", "0.9"), 15, "force", "abc")
    r = api.a.post(f"/designs/{design_id}/ltca", content=text, headers=CSV)
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert {"loc": "row 15, column force", "msg": "'abc' is not a number"} in detail
    assert any(p["loc"] == "row 12, column nx" and "must be a unit vector" in p["msg"]
               for p in detail)
    assert row_counts(api.settings) == before


def test_ltca_of_another_gear_pair_is_rejected_against_the_design(api: Api) -> None:
    design_id = _design(api)
    text = ltca_csv().replace("# teeth_gear: 41", "# teeth_gear: 40")
    r = api.a.post(f"/designs/{design_id}/ltca", content=text, headers=CSV)
    assert r.status_code == 422
    assert r.json()["detail"][0] == {"loc": "row 3, column teeth_gear",
                                     "msg": "teeth_gear is 40 but the design has 41"}
    bad = api.a.post(f"/designs/{design_id}/ltca", content=b"\xff\xfe", headers=CSV)
    assert bad.status_code == 422
    assert bad.json()["detail"] == [{"loc": "body", "msg": "not UTF-8 text: byte 0 is invalid"}]
    assert row_counts(api.settings)["ltca_datasets"] == 0


def test_oversized_upload_is_413_naming_the_limit(api: Api) -> None:
    design_id = _design(api)
    before = row_counts(api.settings)
    just_over = b"#" * (UPLOAD_LIMIT + 1)
    r = api.a.post(f"/designs/{design_id}/ltca", content=just_over, headers=CSV)
    assert r.status_code == 413 and r.json() == TOO_LARGE
    declared = api.a.post(f"/designs/{design_id}/ltca", content=b"#" * (
        UPLOAD_LIMIT + MULTIPART_ALLOWANCE + 1), headers=CSV)
    assert declared.status_code == 413 and declared.json() == TOO_LARGE
    multi = api.a.post(f"/designs/{design_id}/ltca", files={"file": ("x.csv", just_over)})
    assert multi.status_code == 413 and multi.json() == TOO_LARGE
    assert row_counts(api.settings) == before


def test_a_chunked_upload_is_cut_off_while_streaming(api: Api) -> None:
    """No Content-Length: the app counts the body as it arrives and answers 413 after reading
    little more than the limit, whatever the client would go on sending (raw ASGI, since
    TestClient buffers the whole body before calling the app)."""
    design_id = _design(api)
    chunk = b"#" * 65536
    received = 0
    sent: list[dict[str, Any]] = []

    async def receive() -> dict[str, Any]:
        nonlocal received
        received += len(chunk)
        return {"type": "http.request", "body": chunk, "more_body": True}  # never ends

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "POST", "scheme": "http", "path": f"/api/v1/designs/{design_id}/ltca",
             "raw_path": b"", "root_path": "", "query_string": b"",
             "server": ("testserver", 80), "client": ("testclient", 1),
             "headers": [(b"authorization", f"Bearer {api.tenant_a.token}".encode()),
                         (b"content-type", b"text/csv")]}
    app: Any = api.a.app
    anyio.run(app, scope, receive, send)
    assert sent[0]["status"] == 413
    assert json.loads(sent[1]["body"]) == TOO_LARGE
    assert received <= UPLOAD_LIMIT + MULTIPART_ALLOWANCE + len(chunk)
    assert row_counts(api.settings)["ltca_datasets"] == 0


def test_unsupported_media_type_and_unknown_design(api: Api) -> None:
    design_id = _design(api)
    r = api.a.post(f"/designs/{design_id}/ltca", content=ltca_csv(),
                   headers={"Content-Type": "application/xml"})
    assert r.status_code == 415
    assert r.json()["detail"].startswith("unsupported Content-Type 'application/xml'")
    missing = api.a.post("/designs/00000000-0000-0000-0000-000000000000/ltca",
                         content=ltca_csv(), headers=CSV)
    assert missing.status_code == 404 and missing.json() == {"detail": "design not found"}
    assert api.a.get("/ltca/00000000-0000-0000-0000-000000000000").json() == {
        "detail": "LTCA dataset not found"}


def test_mesh_parameters_are_synthesized_once_and_cached(api: Api) -> None:
    design_id = _design(api)
    dataset = api.a.post(f"/designs/{design_id}/ltca", content=ltca_csv(), headers=CSV).json()
    r = api.a.get(f"/ltca/{dataset['id']}/mesh")
    assert r.status_code == 200, r.text
    mesh = r.json()
    assert mesh["model"] == "multi" and mesh["pinion_torque"] == 300.0
    n_if = len(mesh["interfaces"])
    assert n_if == len(dataset["summary"]["pairs"])
    per_roll = mesh["per_roll"]
    assert len(per_roll["roll_angles"]) == 24
    assert len(per_roll["stiffness"]) == 24 and len(per_roll["stiffness"][0]) == n_if
    assert len(per_roll["mesh_point"][0][0]) == 3 and len(per_roll["h_gear"][0][0]) == 6
    assert 1.0 < mesh["contact_ratio"] < 4.0
    assert mesh["interfaces"][0]["stiffness"] > 0
    assert api.a.get(f"/ltca/{dataset['id']}/mesh").json() == mesh
    single = api.a.get(f"/ltca/{dataset['id']}/mesh", params={"model": "single"}).json()
    assert len(single["interfaces"]) == 1 and single["interfaces"][0]["pair"] == 0
    assert row_counts(api.settings)["mesh_parameters"] == 2


def test_mesh_of_several_load_cases_is_the_run_torques(api: Api) -> None:
    """Data with several load cases give the one at the run torque: the query's, else the
    design's operating torque (300 N·m), the rule every run follows (solver.mesh_source)."""
    design_id = _design(api)
    both = api.a.post(f"/designs/{design_id}/ltca", content=ltca_csv((300.0, 330.0)),
                      headers=CSV).json()
    default = api.a.get(f"/ltca/{both['id']}/mesh")
    assert default.status_code == 200 and default.json()["pinion_torque"] == 300.0
    other = api.a.post(f"/designs/{design_id}/ltca", content=ltca_csv((250.0, 330.0)),
                       headers=CSV).json()
    r = api.a.get(f"/ltca/{other['id']}/mesh")
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == "query.torque"
    assert "no load case at pinion torque 300" in r.json()["detail"][0]["msg"]
    url = f"/ltca/{both['id']}/mesh"
    unknown = api.a.get(url, params={"torque": 123.0})
    assert unknown.status_code == 422
    assert "no load case at pinion torque 123" in unknown.json()["detail"][0]["msg"]
    ok = api.a.get(url, params={"torque": 300.0, "stiffness": "incremental"})
    assert ok.status_code == 200 and ok.json()["options"]["stiffness"] == "incremental"
    secant = api.a.get(url, params={"torque": 300.0}).json()
    assert secant["options"]["stiffness"] == "secant"
    assert secant["interfaces"] != ok.json()["interfaces"]
    assert secant == default.json() | {"dataset_id": both["id"]}
    assert row_counts(api.settings)["mesh_parameters"] == 2
