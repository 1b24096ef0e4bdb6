"""Bad input gets a clear 4xx and leaves nothing behind, on SQLite and on PostgreSQL alike
(docs/input-validation.md): strict numbers, finite query floats, text without control
characters and within its column, bounded LTCA headers and JSON nesting, duplicated contact
cells, a JSON 422 for an unparsable body, bounded list pages, and the 503 of a database outage.
Each case asserts the status, the exact problem list and that no row was written."""

from __future__ import annotations

import tempfile
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.api.errors import DATABASE_UNAVAILABLE, RETRY_AFTER_S
from service.settings import Settings
from tests.kit.api import Api
from tests.kit.databases import PG_SERVER, row_counts
from tests.kit.factories import design_body, insert_results, ltca_csv, ltca_json

pytestmark = pytest.mark.integration

CSV = {"Content-Type": "text/csv"}
JSON = {"Content-Type": "application/json"}
NUL = "text contains the control character U+0000 at position {}; control characters are not " \
      "allowed"


def _problems(*pairs: tuple[str, str]) -> dict[str, Any]:
    return {"detail": [{"loc": loc, "msg": msg} for loc, msg in pairs]}


def _refused(api: Api, method: str, url: str, expected: dict[str, Any], status: int = 422,
             **kwargs: Any) -> None:
    """``method url`` answers ``status`` with exactly ``expected`` and writes no row."""
    before = row_counts(api.settings)
    r = api.a.request(method, url, **kwargs)
    assert (r.status_code, r.json()) == (status, expected), r.text[:500]
    assert r.headers["content-type"] == "application/json"
    assert row_counts(api.settings) == before


def _design(api: Api) -> str:
    r = api.a.post("/designs", json=design_body())
    assert r.status_code == 201
    design_id: str = r.json()["id"]
    return design_id


def _with(body: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    node = body
    *parents, leaf = path.split(".")
    for key in parents:
        node = node[key]
    node[leaf] = value
    return body


# -- strict numbers --------------------------------------------------------------------------


@pytest.mark.parametrize("path, value, msg", [
    ("bodies.pinion.mass", True, "Input should be a valid number, not a boolean"),
    ("teeth.pinion", True, "Input should be a valid integer, not a boolean"),
    ("operating.pinion_torque", False, "Input should be a valid number, not a boolean"),
    ("bodies.pinion.mass", "3.0", "Input should be a valid number"),
])
def test_design_numbers_are_strict(api: Api, path: str, value: Any, msg: str) -> None:
    _refused(api, "POST", "/designs", _problems((path, msg)),
             json=_with(design_body(), path, value))


def test_a_boolean_in_a_vector_is_refused_at_its_index(api: Api) -> None:
    body = design_body()
    body["frames"]["pinion"]["origin"] = [0.0, True, 0.0]
    _refused(api, "POST", "/designs", _problems(
        ("frames.pinion.origin.1", "Input should be a valid number, not a boolean")), json=body)


def test_study_spec_numbers_and_name_are_strict(api: Api) -> None:
    design_id = _design(api)
    spec = {"name": "bell\x07", "mesh": {"kind": "constant"},
            "analysis": {"kind": "nltv", "sweep": {"start_hz": True, "stop_hz": 2000.0,
                                                   "n": True}}}
    _refused(api, "POST", "/studies", _problems(
        ("spec.name", "text contains the control character U+0007 at position 4; control "
                      "characters are not allowed"),
        ("spec.analysis.sweep.start_hz", "Input should be a valid number, not a boolean"),
        ("spec.analysis.sweep.n", "Input should be a valid integer, not a boolean")),
        json={"design_id": design_id, "spec": spec})


# -- text: control characters and lengths ----------------------------------------------------


@pytest.mark.parametrize("changes, loc, msg", [
    ({"name": "gear\x00pair"}, "name", NUL.format(4)),
    ({"note": "n\x00"}, "note", "text contains the control character U+0000 at position 1; "
     "control characters other than tab and line breaks are not allowed"),
    ({"name": "g" * 201}, "name", "String should have at most 200 characters"),
    ({"note": "n" * 10_001}, "note", "String should have at most 10000 characters"),
    ({"note": "escape \x1b[31m"}, "note", "text contains the control character U+001B at "
     "position 7; control characters other than tab and line breaks are not allowed"),
])
def test_design_text_is_clean_and_bounded(api: Api, changes: dict[str, Any], loc: str,
                                          msg: str) -> None:
    _refused(api, "POST", "/designs", _problems((loc, msg)), json=design_body(**changes))


def test_multiline_note_with_tabs_is_accepted(api: Api) -> None:
    r = api.a.post("/designs", json=design_body(note="line 1\n\tline 2\r\n"))
    assert r.status_code == 201, r.text


@pytest.mark.parametrize("query, loc, msg", [
    ("source_tool=to%00ol", "query.source_tool", NUL.format(2)),
    ("source_version=1%00", "query.source_version", NUL.format(1)),
    ("notes=a%00b", "query.notes", "text contains the control character U+0000 at position 1; "
     "control characters other than tab and line breaks are not allowed"),
    ("source_tool=" + "t" * 201, "query.source_tool", "String should have at most 200 characters"),
])
def test_ltca_provenance_queries_are_clean_and_bounded(api: Api, query: str, loc: str,
                                                       msg: str) -> None:
    design_id = _design(api)
    _refused(api, "POST", f"/designs/{design_id}/ltca?{query}", _problems((loc, msg)),
             content=ltca_csv(), headers=CSV)


def _csv_with(key: str, value: str) -> str:
    lines = ltca_csv().split("\n")
    row = next(k for k, line in enumerate(lines) if line.startswith(f"# {key}:"))
    lines[row] = f"# {key}: {value}"
    return "\n".join(lines)


def test_ltca_header_strings_longer_than_their_column_are_422(api: Api) -> None:
    design_id = _design(api)
    text = _csv_with("source_version", "v" * 101)
    row = 1 + next(k for k, x in enumerate(text.split("\n")) if x.startswith("# source_version"))
    _refused(api, "POST", f"/designs/{design_id}/ltca", _problems(
        (f"row {row}, column source_version",
         "source version is 101 characters long, more than the limit of 100")),
        content=text, headers=CSV)


def test_ltca_json_header_with_nul_is_422(api: Api) -> None:
    design_id = _design(api)
    text = ltca_json().replace('"tool": "hypodyn-builtin-ltca"', '"tool": "hypodyn\\u0000"')
    _refused(api, "POST", f"/designs/{design_id}/ltca", _problems(
        ("source.tool", "source tool contains the control character U+0000 at position 7; "
                        "control characters are not allowed")), content=text, headers=JSON)


# -- LTCA uploads: nesting, duplicated cells, duplicated keys --------------------------------


def test_ltca_json_nested_990_levels_is_422(api: Api) -> None:
    design_id = _design(api)
    text = '{"units": ' + "[" * 990 + "]" * 990 + "}"
    _refused(api, "POST", f"/designs/{design_id}/ltca", _problems(
        ("line 1, column 26", "invalid JSON: arrays and objects nested more than 16 levels "
                              "deep (a hypodyn-ltca file needs 6)")), content=text, headers=JSON)


def test_ltca_duplicated_cell_row_is_422_naming_both_rows(api: Api) -> None:
    design_id = _design(api)
    lines = ltca_csv().split("\n")
    first = next(k for k, line in enumerate(lines) if not line.startswith("#")) + 1  # 0-based
    text = "\n".join([*lines[:first + 1], lines[first], *lines[first + 1:]])
    _refused(api, "POST", f"/designs/{design_id}/ltca", _problems(
        (f"row {first + 2}, column x",
         f"duplicate cell: the same roll_index, pair, flank and position as the cell at row "
         f"{first + 1}; give each contact cell once")), content=text, headers=CSV)


def test_ltca_duplicated_json_key_is_422_naming_it(api: Api) -> None:
    design_id = _design(api)
    text = ltca_json().replace('"teeth_gear": 41', '"teeth_gear": 41, "teeth_gear": 41')
    _refused(api, "POST", f"/designs/{design_id}/ltca",
             _problems(("teeth_gear", "duplicate key 'teeth_gear'")), content=text,
             headers=JSON)


# -- unparsable bodies: a JSON 422, never FastAPI's bare 400 --------------------------------


@pytest.mark.parametrize("content, msg", [
    (b'{"name": "\xff"}', "the body is not valid UTF-8: byte 10 (0xff) is invalid"),
    (b'{"name": ' + b"[" * 5000 + b"]" * 5000 + b"}",
     "the JSON body nests arrays and objects too deeply to parse"),
])
def test_unparsable_json_body_is_a_located_422(api: Api, content: bytes, msg: str) -> None:
    _refused(api, "POST", "/designs", _problems(("body", msg)), content=content, headers=JSON)


# -- query floats and query text -------------------------------------------------------------


@pytest.mark.parametrize("torque", ["inf", "-inf", "nan", "Infinity"])
def test_mesh_torque_must_be_finite(api: Api, torque: str) -> None:
    design_id = _design(api)
    dataset = api.a.post(f"/designs/{design_id}/ltca", content=ltca_csv(), headers=CSV).json()
    _refused(api, "GET", f"/ltca/{dataset['id']}/mesh?torque={torque}",
             _problems(("query.torque", "Input should be a finite number")))


@pytest.fixture()
def stored(api: Api) -> tuple[str, str]:
    """(study id, run id) of stored results with tooth histories of pairs 0 and 1."""
    design_id = _design(api)
    study_id, run_ids = insert_results(api.settings, api.tenant_a.project_id, design_id,
                                       [[1e-6, 3e-6]])
    return str(study_id), str(run_ids[0])


@pytest.mark.parametrize("query, loc, msg", [
    ("filter=dte_rms>1%00", "query.filter.0", NUL.format(9)),
    ("filter=dte_rms>0&filter=" + "d" * 201, "query.filter.1",
     "String should have at most 200 characters"),
    ("&".join(["filter=dte_rms>0"] * 51), "query.filter",
     "List should have at most 50 items after validation, not 51"),
    ("filter=dte_rms>inf", "query.filter",
     "column 'dte_rms' needs a finite number, not 'inf'"),
])
def test_study_point_filters_are_clean_bounded_and_finite(api: Api, stored: tuple[str, str],
                                                          query: str, loc: str, msg: str) -> None:
    _refused(api, "GET", f"/studies/{stored[0]}/points?{query}", _problems((loc, msg)))


def test_run_filter_and_direction_queries_are_clean(api: Api, stored: tuple[str, str]) -> None:
    study_id, run_id = stored
    _refused(api, "GET", f"/studies/{study_id}/runs?any_point=dte_rms%3E0%01",
             _problems(("query.any_point.0", "text contains the control character U+0001 at "
                                             "position 9; control characters are not allowed")))
    _refused(api, "GET", f"/runs/{run_id}/tooth-history?point=0&pair=0&direction=up%00",
             _problems(("query.direction", NUL.format(2))))


@pytest.mark.parametrize("body, loc, msg", [
    ({"required_life_h": True}, "required_life_h",
     "Input should be a valid number, not a boolean"),
    ({"torque_bin_edges": [0.0, False]}, "torque_bin_edges.1",
     "Input should be a valid number, not a boolean"),
    ({"duty": [{"point": "run0:independent/0", "duration_s": 1.0, "label": "a\x00"}]},
     "duty.0.label", NUL.format(1)),
])
def test_durability_request_numbers_and_labels_are_strict(api: Api, stored: tuple[str, str],
                                                          body: dict[str, Any], loc: str,
                                                          msg: str) -> None:
    _refused(api, "POST", f"/runs/{stored[1]}/durability", _problems((loc, msg)), json=body)


# -- bounded lists ---------------------------------------------------------------------------


def test_design_list_items_are_summaries_without_bodies(api: Api) -> None:
    design_id = _design(api)
    page = api.a.get("/designs").json()
    assert page["count"] == 1
    assert set(page["data"][0]) == {"id", "created", "project_id", "name", "content_hash"}
    assert "body" in api.a.get(f"/designs/{design_id}").json()
    assert api.a.get("/designs?limit=1001").status_code == 422


def test_tooth_history_index_is_paginated(api: Api, stored: tuple[str, str]) -> None:
    _, run_id = stored
    first = api.a.get(f"/runs/{run_id}/tooth-histories?limit=1").json()
    second = api.a.get(f"/runs/{run_id}/tooth-histories?limit=1&offset=1").json()
    assert (first["count"], second["count"]) == (2, 2)
    assert [e["pair"] for e in first["data"] + second["data"]] == [0, 1]


# -- a database outage: 503 with Retry-After -------------------------------------------------


def _unreachable(kind: str) -> Settings:
    """Settings whose database cannot be reached: a PostgreSQL port where nothing listens, or
    a SQLite file in a directory that does not exist."""
    url = {"postgresql": "postgresql://postgres@127.0.0.1:1/hypodyn",
           "sqlite": "sqlite:////nonexistent-hypodyn-dir/db.sqlite"}[kind]
    return Settings(data_dir=tempfile.mkdtemp(), database_url=url, broker_url=None)


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
@pytest.mark.parametrize("method, path", [
    ("GET", "/api/v1/designs"), ("POST", "/api/v1/designs"), ("GET", "/api/v1/studies")])
def test_database_outage_is_503_json_with_retry_after(kind: str, method: str, path: str
                                                       ) -> None:
    with TestClient(create_app(_unreachable(kind)),
                    headers={"Authorization": "Bearer some-token"}) as client:
        r = client.request(method, path, json=design_body() if method == "POST" else None)
    assert (r.status_code, r.json()) == (503, {"detail": DATABASE_UNAVAILABLE})
    assert r.headers["content-type"] == "application/json"
    assert r.headers["retry-after"] == str(RETRY_AFTER_S)


@pytest.mark.parametrize("database", ["postgresql"], indirect=True)  # SQLite has no server
def test_connection_killed_under_the_api_is_503_then_recovers(api: Api) -> None:
    """A PostgreSQL backend terminated under a pooled connection: 503, then the next request
    reconnects and succeeds."""
    assert api.settings.database.startswith("postgresql")
    _design(api)
    name = api.settings.database.rsplit("/", 1)[1]
    answers = []
    for _ in range(2):
        with psycopg.connect(f"{PG_SERVER}/postgres", autocommit=True) as conn:
            conn.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                         "WHERE datname = %s AND pid <> pg_backend_pid()", (name,))
        r = api.a.get("/designs")
        answers.append((r.status_code, r.json() if r.status_code == 503 else r.json()["count"]))
        if r.status_code == 503:
            assert r.headers["retry-after"] == str(RETRY_AFTER_S)
    assert all(a in ((503, {"detail": DATABASE_UNAVAILABLE}), (200, 1)) for a in answers)
    r = api.a.get("/designs")
    assert (r.status_code, r.json()["count"]) == (200, 1)

