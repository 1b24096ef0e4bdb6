"""Results: run summary tables, filters across a study, tooth-history slices, bulk exports
(Parquet with units and provenance, CSV) and PNG plots, on results stored as a worker would."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass

import pyarrow.csv as pa_csv  # type: ignore[import-untyped]
import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest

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
    assert independent[0]["extra"] == {"slot_force_max": [1.0, 2.0]}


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
