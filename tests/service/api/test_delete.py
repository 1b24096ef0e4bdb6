"""DELETE of designs, LTCA datasets and studies, and ``hypodyn admin prune``: every dependent
row and every array blob nothing references goes, blobs still referenced stay, live work is a
409 that changes nothing, another project's resource is a 404. On SQLite and PostgreSQL."""

from __future__ import annotations

import json
import uuid
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from sqlalchemy import ForeignKey, select, update
from typer.testing import CliRunner

from service.cli.main import app as cli
from service.db import models
from service.db.models import Base
from service.db.session import session_factory, write_session
from service.retention import BLOB_REFERENCES
from tests.kit.api import Api
from tests.kit.databases import count, row_counts
from tests.kit.factories import design_body, insert_results, ltca_csv

pytestmark = pytest.mark.integration

CSV = {"Content-Type": "text/csv"}


def _design(api: Api) -> str:
    r = api.a.post("/designs", json=design_body())
    assert r.status_code in (200, 201), r.text
    design_id: str = r.json()["id"]
    return design_id


def _dataset(api: Api, design_id: str) -> str:
    r = api.a.post(f"/designs/{design_id}/ltca", content=ltca_csv(), headers=CSV)
    assert r.status_code in (200, 201), r.text
    dataset_id: str = r.json()["id"]
    return dataset_id


def _study(api: Api, design_id: str, runs: int = 2) -> tuple[uuid.UUID, list[uuid.UUID]]:
    """A finished study of ``runs`` runs, 3 points each, tooth histories (2 blobs per run)."""
    return insert_results(api.settings, api.tenant_a.project_id, design_id,
                          [[1e-6, 2e-6, 3e-6]] * runs)


def _set(api: Api, model: Any, row_id: Any, **values: Any) -> None:
    with write_session(api.settings) as session:
        row = session.get_one(model, uuid.UUID(str(row_id)))
        for name, value in values.items():
            setattr(row, name, value)


def _blob_ids(api: Api) -> set[uuid.UUID]:
    with session_factory(api.settings)() as session:
        return set(session.scalars(select(models.ArrayBlob.id)))


def test_every_blob_reference_is_known_to_the_retention_module() -> None:
    """A new column pointing at array_blobs must join BLOB_REFERENCES, or pruning would delete
    blobs it still uses."""
    referencing = {(fk.parent.table.name, fk.parent.name) for table in Base.metadata.tables.values()
                   for fk in table.foreign_keys if isinstance(fk, ForeignKey)
                   and fk.column.table.name == "array_blobs"}
    assert referencing == {(c.class_.__tablename__, c.key) for c in BLOB_REFERENCES}


def test_delete_a_study_removes_its_rows_and_its_blobs_only(api: Api) -> None:
    design_id = _design(api)
    doomed, doomed_runs = _study(api, design_id)
    kept, _ = _study(api, design_id)
    _dataset(api, design_id)
    before = row_counts(api.settings)
    assert before["tooth_histories"] == 8 and before["array_blobs"] == 9  # + the LTCA file

    assert api.b.delete(f"/studies/{doomed}").json() == {"detail": "study not found"}
    assert row_counts(api.settings) == before  # another project's: a 404 that changes nothing
    r = api.a.delete(f"/studies/{doomed}")
    assert (r.status_code, r.content) == (204, b"")
    after = row_counts(api.settings)
    assert count(api.settings, models.Study, id=doomed) == 0
    assert all(count(api.settings, models.Run, id=run) == 0 for run in doomed_runs)
    assert {t: before[t] - after[t] for t in before if before[t] != after[t]} == {
        "studies": 1, "runs": 2, "run_points": 6, "tooth_histories": 4, "array_blobs": 4}
    # the other study, its histories and blobs and the dataset's file are untouched
    assert api.a.get(f"/studies/{kept}/points").json()["count"] == 6
    with session_factory(api.settings)() as session:
        referenced = set(session.scalars(select(models.ToothHistory.blob_id))) | set(
            session.scalars(select(models.LtcaDataset.raw_blob_id)))
    assert referenced == _blob_ids(api)
    assert api.a.get(f"/studies/{doomed}").status_code == 404
    assert api.a.delete(f"/studies/{doomed}").json() == {"detail": "study not found"}


def test_delete_is_refused_while_work_runs_and_changes_nothing(api: Api) -> None:
    design_id = _design(api)
    dataset_id = _dataset(api, design_id)
    study_id, run_ids = _study(api, design_id)
    _set(api, models.Study, study_id, state="running",
         spec={"mesh": {"kind": "ltca", "ltca_dataset_id": dataset_id}})
    _set(api, models.Run, run_ids[1], state="running")
    before = row_counts(api.settings)

    r = api.a.delete(f"/studies/{study_id}")
    assert r.status_code == 409
    assert r.json()["detail"] == (f"study {study_id} is running: cancel the study and wait "
                                  "until it has ended before deleting it")
    r = api.a.delete(f"/ltca/{dataset_id}")
    assert r.status_code == 409
    assert r.json()["detail"] == (
        f"LTCA dataset {dataset_id} is in use: study {study_id} is running; cancel the study "
        "and wait until it has ended before deleting the dataset")
    r = api.a.delete(f"/designs/{design_id}")
    assert r.status_code == 409
    assert r.json()["detail"].startswith(f"design {design_id} is in use: study {study_id} is")
    assert row_counts(api.settings) == before

    # the study ended but one run is still running (cancelled, stopping at a chunk boundary)
    _set(api, models.Study, study_id, state="cancelled")
    r = api.a.delete(f"/studies/{study_id}")
    assert r.status_code == 409
    assert r.json()["detail"].startswith(f"study {study_id} has a running run")
    # a live durability analysis of a finished study
    _set(api, models.Run, run_ids[1], state="succeeded")
    with write_session(api.settings) as session:
        analysis = models.DurabilityAnalysis(project_id=api.tenant_a.project_id,
                                             study_id=study_id, scope="study", spec={},
                                             state="queued")
        session.add(analysis)
        session.flush()
        analysis_id = analysis.id
    r = api.a.delete(f"/studies/{study_id}")
    assert r.status_code == 409
    assert r.json()["detail"].startswith(f"durability analysis {analysis_id} is queued")
    assert row_counts(api.settings)["runs"] == before["runs"]

    _set(api, models.DurabilityAnalysis, analysis_id, state="succeeded")
    assert api.a.delete(f"/ltca/{dataset_id}").status_code == 204  # finished: allowed
    assert api.a.delete(f"/studies/{study_id}").status_code == 204
    assert count(api.settings, models.DurabilityAnalysis) == 0


def test_delete_an_ltca_dataset_removes_its_file_and_mesh_cache(api: Api) -> None:
    design_id = _design(api)
    dataset_id = _dataset(api, design_id)
    assert api.a.get(f"/ltca/{dataset_id}/mesh").status_code == 200  # caches mesh parameters
    assert count(api.settings, models.MeshParameters) == 1
    blobs = _blob_ids(api)
    assert len(blobs) == 1

    assert api.b.delete(f"/ltca/{dataset_id}").status_code == 404  # another project's
    r = api.a.delete(f"/ltca/{dataset_id}")
    assert r.status_code == 204
    assert count(api.settings, models.LtcaDataset) == 0
    assert count(api.settings, models.MeshParameters) == 0
    assert _blob_ids(api) == set()
    assert api.a.get(f"/ltca/{dataset_id}").status_code == 404
    assert api.a.get(f"/designs/{design_id}").status_code == 200


def test_delete_a_design_removes_everything_made_from_it(api: Api) -> None:
    design_id = _design(api)
    _dataset(api, design_id)
    _study(api, design_id)
    _study(api, design_id)
    other = api.b.post("/designs", json=design_body()).json()["id"]  # project B, same body
    before = row_counts(api.settings)

    assert api.b.delete(f"/designs/{design_id}").status_code == 404
    assert row_counts(api.settings) == before
    r = api.a.delete(f"/designs/{design_id}")
    assert r.status_code == 204
    after = row_counts(api.settings)
    assert {t: before[t] - after[t] for t in before if before[t] != after[t]} == {
        "designs": 1, "ltca_datasets": 1, "studies": 2, "runs": 4, "run_points": 12,
        "tooth_histories": 8, "array_blobs": 9}
    assert api.a.get(f"/designs/{design_id}").status_code == 404
    assert api.b.get(f"/designs/{other}").status_code == 200


def _prune(api: Api, *args: str) -> dict[str, Any]:
    pg = api.settings.database.startswith("postgresql")
    runner = CliRunner(env={"HYPODYN_DATA_DIR": str(api.settings.data_dir),
                            "HYPODYN_DATABASE_URL": api.settings.database if pg else None})
    result = runner.invoke(cli, ["admin", "prune", *args])
    assert result.exit_code == 0, result.output
    out: dict[str, Any] = json.loads(result.stdout) if "--json" in args else {
        "text": result.stdout}
    return out


def test_admin_prune_removes_old_cancelled_studies_and_orphaned_blobs(api: Api) -> None:
    design_id = _design(api)
    _dataset(api, design_id)
    old, _ = _study(api, design_id)
    recent, _ = _study(api, design_id)
    done, _ = _study(api, design_id)
    live, live_runs = _study(api, design_id)
    long_ago = datetime.now(UTC) - timedelta(days=40)
    _set(api, models.Study, old, state="cancelled", finished=long_ago)
    _set(api, models.Study, recent, state="cancelled", finished=datetime.now(UTC))
    _set(api, models.Study, done, finished=long_ago)  # completed: kept however old
    _set(api, models.Study, live, state="cancelled", finished=long_ago)
    _set(api, models.Run, live_runs[0], state="running")  # still stopping: kept
    with write_session(api.settings) as session:  # an orphan, as a crash could leave
        orphan = models.ArrayBlob(sha256="0" * 64, dtype="<f8", shape=[0], nbytes=0, data=b"")
        session.add(orphan)
    before = row_counts(api.settings)

    dry = _prune(api, "--older-than", "30", "--dry-run", "--json")
    assert [s["id"] for s in dry["studies"]] == [str(old)]
    assert dry["removed"] == {"array_blobs": 5, "run_points": 6, "runs": 2, "studies": 1,
                              "tooth_histories": 4}
    assert row_counts(api.settings) == before

    text = _prune(api, "--older-than", "30")["text"]
    assert f"removed cancelled study {old} (stored, ended " in text
    assert text.rstrip().endswith(
        "removed: 5 array_blobs, 6 run_points, 2 runs, 1 studies, 4 tooth_histories")
    assert count(api.settings, models.Study, id=old) == 0
    assert count(api.settings, models.ArrayBlob, id=orphan.id) == 0
    assert {s for s in (recent, done, live) if count(api.settings, models.Study, id=s)} == {
        recent, done, live}
    assert count(api.settings, models.LtcaDataset) == 1  # its file is referenced: kept
    assert _prune(api, "--older-than", "30", "--json")["removed"] == {}


def test_admin_prune_deletes_old_idempotency_keys_only_when_asked(api: Api) -> None:
    key = {"Idempotency-Key": "old-key"}
    first = api.a.post("/designs", json=design_body(), headers=key)
    assert first.status_code == 201
    assert api.a.post("/designs", json=design_body(), headers=key).status_code == 200
    fresh = api.a.post("/designs", json={**design_body(), "name": "fresh"},
                       headers={"Idempotency-Key": "fresh-key"})
    assert fresh.status_code == 201
    with write_session(api.settings) as session:
        session.execute(update(models.IdempotencyRecord).where(
            models.IdempotencyRecord.key == "old-key").values(
            created=datetime.now(UTC) - timedelta(days=40)))
    assert "idempotency_records" not in _prune(api, "--older-than", "30", "--json")["removed"]
    assert count(api.settings, models.IdempotencyRecord) == 2
    dry = _prune(api, "--older-than", "30", "--keys-older-than", "30", "--dry-run", "--json")
    assert dry["removed"] == {"idempotency_records": 1}
    assert count(api.settings, models.IdempotencyRecord) == 2
    text = _prune(api, "--older-than", "30", "--keys-older-than", "30")["text"]
    assert text.rstrip().endswith("removed: 1 idempotency_records")
    assert [r.key for r in _records(api)] == ["fresh-key"]
    # the old key is free again: another body with it is a new request, not a 409
    other = {**design_body(), "name": "another"}
    assert api.a.post("/designs", json=other, headers={"Idempotency-Key": "fresh-key"}
                      ).status_code == 409
    again = api.a.post("/designs", json=other, headers=key)
    assert again.status_code == 201 and again.json()["id"] != first.json()["id"]


def _records(api: Api) -> list[models.IdempotencyRecord]:
    with session_factory(api.settings)() as session:
        return list(session.scalars(select(models.IdempotencyRecord)))


def test_admin_prune_refuses_a_bad_age(api: Api) -> None:
    runner = CliRunner(env={"HYPODYN_DATA_DIR": str(api.settings.data_dir)})
    result = runner.invoke(cli, ["admin", "prune", "--older-than", "-1"])
    assert result.exit_code == 2
    assert "should be greater than or equal to 0" in result.output
