"""Results: run summary tables, filters across a study, tooth-history slices, bulk exports
(Parquet with units and provenance, CSV) and PNG plots, on results stored as a worker would."""

from __future__ import annotations

import io
import json
import uuid
from dataclasses import dataclass

import pyarrow.csv as pa_csv  # type: ignore[import-untyped]
import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest

from service.api.app import GZIP_MIN_BYTES
from service.db.models import Study
from service.db.session import write_session
from service.export import hypodyn_version
from tests.kit.api import Api
from tests.kit.factories import design_body, insert_results

pytestmark = pytest.mark.integration

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass
class Stored:
    study_id: str
    run_ids: list[str]
    design_hash: str


@pytest.fixture()
def stored(api: Api) -> Stored:
    """A study of 3 runs; peak-to-peak DTE (m) per point at 1000, 2000, 3000 Hz."""
    design = api.a.post("/designs", json=design_body()).json()
    nan = api.settings.database.startswith("postgresql")  # SQLite cannot store NaN
    study_id, run_ids = insert_results(
        api.settings, api.tenant_a.project_id, design["id"],
        [[1e-6, 1.5e-6, 1e-6], [1e-6, 2.5e-6, 3e-6], [4e-6, 1e-6, 1e-6]], nan_point=nan)
    return Stored(str(study_id), [str(r) for r in run_ids], design["content_hash"])


def test_run_and_its_summary_table(api: Api, stored: Stored) -> None:
    run = api.a.get(f"/runs/{stored.run_ids[1]}").json()
    assert run["index"] == 1 and run["state"] == "succeeded"
    assert run["parameters"] == {"backlash": 2e-4}
    assert run["created"].endswith("Z") or "+00:00" in run["created"]
    page = api.a.get(f"/runs/{stored.run_ids[1]}/points").json()
    independent = [p for p in page["data"] if p["direction"] == "independent"]
    assert [p["dte_peak_to_peak"] for p in independent] == [1e-6, 2.5e-6, 3e-6]
    assert [p["mesh_frequency_hz"] for p in independent] == [1000.0, 2000.0, 3000.0]
    assert "extra" not in independent[0]  # slim rows by default; the arrays on request
    full = api.a.get(f"/runs/{stored.run_ids[1]}/points", params={"include": "extra"}).json()
    assert full["data"][0]["extra"] == {"slot_force_max": [1.0, 2.0]}
    assert [{k: v for k, v in p.items() if k != "extra"} for p in full["data"]] == page["data"]


def test_study_points_filtered_on_computed_quantities(api: Api, stored: Stored) -> None:
    url = f"/studies/{stored.study_id}/points"
    hits = api.a.get(url, params={"filter": "dte_peak_to_peak>2e-6"}).json()
    assert hits["count"] == 3
    assert sorted((p["run_index"], p["point_index"]) for p in hits["data"]) == [
        (1, 1), (1, 2), (2, 0)]
    assert hits["data"][0]["parameters"] == {"backlash": 2e-4}
    both = api.a.get(url, params=[("filter", "dte_peak_to_peak >= 2.5e-6"),
                                  ("filter", "mesh_frequency_hz<2500")]).json()
    assert [(p["run_index"], p["point_index"]) for p in both["data"]] == [(1, 1), (2, 0)]
    text = api.a.get(url, params={"filter": "direction=independent", "limit": 2}).json()
    assert text["count"] == 9 and len(text["data"]) == 2


def test_study_summary_rows_are_slim_unless_extra_is_asked_for(api: Api, stored: Stored
                                                               ) -> None:
    url = f"/studies/{stored.study_id}/points"
    slim = api.a.get(url, params={"filter": "direction=independent"}).json()
    full = api.a.get(url, params={"filter": "direction=independent", "include": "extra"}).json()
    assert slim["count"] == full["count"] == 9
    assert all("extra" not in p for p in slim["data"])
    assert all(p["extra"] == {"slot_force_max": [1.0, 2.0]} for p in full["data"])
    assert [{k: v for k, v in p.items() if k != "extra"} for p in full["data"]] == slim["data"]
    assert list(slim["data"][0]) == [
        "run_id", "direction", "point_index", "mesh_frequency_hz", "status", "period",
        "dte_rms", "dte_peak_to_peak", "angular_dte_rms", "angular_dte_peak_to_peak",
        "mean_force", "dynamic_force_rms", "dynamic_force_peak_to_peak", "dynamic_factor",
        "max_pair_force", "regime", "separation_fraction", "run_index", "parameters"]
    bad = api.a.get(url, params={"include": "everything"})
    assert bad.status_code == 422
    assert bad.json()["detail"][0]["loc"] == "query.include.0"


def test_summary_and_status_answer_304_to_their_etag(api: Api, stored: Stored) -> None:
    """A client polling with If-None-Match gets 304 and no body until the answer changes."""
    for url in (f"/studies/{stored.study_id}/points", f"/runs/{stored.run_ids[0]}/points",
                f"/studies/{stored.study_id}"):
        first = api.a.get(url)
        tag = first.headers["etag"]
        assert tag.startswith('W/"') and first.headers["cache-control"] == "private, no-cache"
        again = api.a.get(url, headers={"If-None-Match": tag})
        assert (again.status_code, again.content, again.headers["etag"]) == (304, b"", tag)
        other = api.a.get(url, headers={"If-None-Match": 'W/"0123", "abcd"'})
        assert other.status_code == 200 and other.json() == first.json()
    # another page, or another filter, is another answer
    url = f"/studies/{stored.study_id}/points"
    tag = api.a.get(url).headers["etag"]
    assert api.a.get(url, params={"limit": 2}, headers={"If-None-Match": tag}).status_code == 200
    # a change of the study is a new answer
    study_tag = api.a.get(f"/studies/{stored.study_id}").headers["etag"]
    with write_session(api.settings) as session:
        session.get_one(Study, uuid.UUID(stored.study_id)).name = "renamed"
    changed = api.a.get(f"/studies/{stored.study_id}", headers={"If-None-Match": study_tag})
    assert changed.status_code == 200 and changed.json()["name"] == "renamed"
    # another project's study is still a 404, ETag or not
    assert api.b.get(url, headers={"If-None-Match": "*"}).status_code == 404


def test_large_summaries_are_gzip_compressed_on_request(api: Api, stored: Stored) -> None:
    url = f"/studies/{stored.study_id}/points"
    plain = api.a.get(url, params={"include": "extra"}, headers={"Accept-Encoding": "identity"})
    assert "content-encoding" not in plain.headers and len(plain.content) >= GZIP_MIN_BYTES
    packed = api.a.get(url, params={"include": "extra"}, headers={"Accept-Encoding": "gzip"})
    assert packed.headers["content-encoding"] == "gzip"
    assert int(packed.headers["content-length"]) < len(plain.content) / 3
    assert packed.json() == plain.json()
    small = api.a.get(f"/studies/{stored.study_id}", headers={"Accept-Encoding": "gzip"})
    assert "content-encoding" not in small.headers  # below GZIP_MIN_BYTES


def test_nan_never_matches_a_filter(api: Api, stored: Stored) -> None:
    """PostgreSQL orders NaN above every number; a dynamic factor of NaN must not count as
    'greater than 1' (on SQLite NaN cannot be stored, so the rows are absent there)."""
    url = f"/studies/{stored.study_id}/points"
    above = api.a.get(url, params={"filter": "dynamic_factor>1"}).json()
    assert above["count"] == 9
    if api.settings.database.startswith("postgresql"):
        everything = api.a.get(url).json()
        assert everything["count"] == 12
        nan_rows = [p for p in everything["data"] if p["direction"] == "up"]
        assert [p["dynamic_factor"] for p in nan_rows] == [None] * 3


def test_runs_where_any_point_exceeds_a_threshold(api: Api, stored: Stored) -> None:
    """'Runs where the peak-to-peak DTE at any point exceeds 2 µm.'"""
    url = f"/studies/{stored.study_id}/runs"
    page = api.a.get(url, params={"any_point": "dte_peak_to_peak>2e-6"}).json()
    assert [r["index"] for r in page["data"]] == [1, 2] and page["count"] == 2
    joint = api.a.get(url, params=[("any_point", "dte_peak_to_peak>2e-6"),
                                   ("any_point", "mesh_frequency_hz>1500")]).json()
    assert [r["index"] for r in joint["data"]] == [1]
    assert api.a.get(url, params={"state": "failed"}).json()["count"] == 0
    assert api.a.get(url).json()["count"] == 3


def test_bad_filters_are_422_naming_the_column(api: Api, stored: Stored) -> None:
    url = f"/studies/{stored.study_id}/points"
    r = api.a.get(url, params=[("filter", "dte_pp>2e-6"), ("filter", "regime>x")])
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert detail[0]["loc"] == "query.filter"
    assert detail[0]["msg"].startswith("unknown column 'dte_pp'; filterable columns: ")
    assert detail[1]["msg"] == "column 'regime' is text: only = and != apply, not >"
    for bad, msg in (("dte_rms>abc", "column 'dte_rms' needs a number, not 'abc'"),
                     ("dte_rms", "'dte_rms' is not 'column op value' with op one of "
                                 "> >= < <= = !=")):
        r = api.a.get(url, params={"filter": bad})
        assert r.json()["detail"] == [{"loc": "query.filter", "msg": msg}]
    r = api.a.get(f"/studies/{stored.study_id}/runs", params={"any_point": "nope=1"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == "query.any_point"


def test_tooth_history_index_and_slice(api: Api, stored: Stored) -> None:
    run = stored.run_ids[0]
    index = api.a.get(f"/runs/{run}/tooth-histories").json()
    assert index["count"] == 2
    assert index["data"][1] == {"direction": "independent", "point_index": 0, "pair": 1,
                                "mesh_frequency_hz": 1000.0, "n_samples": 50}
    r = api.a.get(f"/runs/{run}/tooth-history", params={"point": 0, "pair": 1,
                                                         "direction": "independent"})
    assert r.status_code == 200
    h = r.json()
    assert h["units"] == {"time": "s", "roll_angle": "rad", "force": "N",
                          "quasi_static_force": "N"}
    assert len(h["time"]) == h["n_samples"] == 50
    assert h["force"][0] == pytest.approx(1001.0) and h["quasi_static_force"][0] == 900.0
    missing = api.a.get(f"/runs/{run}/tooth-history", params={"point": 1, "pair": 1})
    assert missing.status_code == 404 and missing.json() == {"detail": "tooth history not found"}


def test_parquet_export_has_parameters_units_and_provenance(api: Api, stored: Stored) -> None:
    r = api.a.get(f"/studies/{stored.study_id}/export.parquet")
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/vnd.apache.parquet"
    table = pq.read_table(io.BytesIO(r.content))
    n_points = 12 if api.settings.database.startswith("postgresql") else 9
    assert table.num_rows == n_points
    names = table.column_names
    assert names[:4] == ["run_id", "run_index", "run_state", "param.backlash"]
    assert {"dte_peak_to_peak", "mesh_frequency_hz", "regime", "extra"} <= set(names)
    meta = {k.decode(): v.decode() for k, v in table.schema.metadata.items()}
    assert meta["hypodyn.study_id"] == stored.study_id
    assert meta["hypodyn.design_hash"] == stored.design_hash
    assert meta["hypodyn.version"] == hypodyn_version()
    units = json.loads(meta["hypodyn.units"])
    assert units["dte_peak_to_peak"] == "m" and units["mesh_frequency_hz"] == "Hz"
    assert sorted(table.column("param.backlash").to_pylist())[-1] == pytest.approx(3e-4)


def test_csv_export_and_tooth_history_parquet(api: Api, stored: Stored) -> None:
    r = api.a.get(f"/studies/{stored.study_id}/export.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    table = pa_csv.read_csv(io.BytesIO(r.content))
    assert "param.backlash" in table.column_names and table.num_rows >= 9
    h = api.a.get(f"/studies/{stored.study_id}/tooth-histories.parquet")
    assert h.status_code == 200
    histories = pq.read_table(io.BytesIO(h.content))
    assert histories.num_rows == 3 * 2 * 50
    assert histories.column_names[:7] == ["run_id", "run_index", "direction", "point_index",
                                          "pair", "mesh_frequency_hz", "sample"]
    meta = histories.schema.metadata
    assert json.loads(meta[b"hypodyn.units"])["force"] == "N"
    assert meta[b"hypodyn.table"] == b"tooth_histories"


def test_exports_of_a_study_without_results(api: Api) -> None:
    design = api.a.post("/designs", json=design_body()).json()
    study_id, _ = insert_results(api.settings, api.tenant_a.project_id, design["id"], [])
    for path in ("export.parquet", "export.csv", "tooth-histories.parquet"):
        assert api.a.get(f"/studies/{study_id}/{path}").status_code == 200


def test_plots_are_png(api: Api, stored: Stored) -> None:
    run = stored.run_ids[1]
    fr = api.a.get(f"/runs/{run}/plots/frequency-response.png")
    assert fr.status_code == 200 and fr.headers["content-type"] == "image/png"
    assert fr.content.startswith(PNG_MAGIC)
    th = api.a.get(f"/runs/{run}/plots/tooth-history.png", params={"point": 0, "pair": 0})
    assert th.status_code == 200 and th.content.startswith(PNG_MAGIC)
    assert api.a.get(f"/runs/{run}/plots/tooth-history.png",
                     params={"point": 0, "pair": 7}).status_code == 404


def test_unknown_ids_are_404(api: Api) -> None:
    zero = "00000000-0000-0000-0000-000000000000"
    assert api.a.get(f"/runs/{zero}").json() == {"detail": "run not found"}
    assert api.a.get(f"/runs/{zero}/points").json() == {"detail": "run not found"}
    assert api.a.get(f"/studies/{zero}/points").json() == {"detail": "study not found"}
    assert api.a.get(f"/studies/{zero}/export.parquet").json() == {"detail": "study not found"}
