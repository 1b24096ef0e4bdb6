"""Helpers of the worker tests: databases, small studies of the reference design, waits
and the exactly-once check."""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psycopg
from sqlalchemy import delete, func, select

from service import repository
from service.db import models
from service.db.session import session_factory, write_session
from service.settings import Settings
from solver.reference import reference_design

PG_SERVER = os.environ.get("HYPODYN_TEST_PG", "postgresql://postgres@127.0.0.1:5432")
PG_DATABASE = "hypodyn_worker_test"
PG_URL = f"{PG_SERVER}/{PG_DATABASE}"
#: Settings of the tests: small chunks, a fast reaper.
TEST_SETTINGS: dict[str, Any] = {"broker_url": None, "sweep_chunk_points": 2,
                                 "embedded_workers": 2, "reaper_interval_s": 0.2,
                                 "heartbeat_timeout_s": 30.0, "max_attempts": 3}


#: ``submit(settings, spec, dispatch=True, key=None)`` → the committed study's id.
Submit = Callable[..., uuid.UUID]


def pg_available() -> bool:
    try:
        with psycopg.connect(f"{PG_SERVER}/postgres", connect_timeout=2):
            return True
    except psycopg.OperationalError:
        return False


def recreate_pg() -> None:
    with psycopg.connect(f"{PG_SERVER}/postgres", autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{PG_DATABASE}" WITH (FORCE)')
        conn.execute(f'CREATE DATABASE "{PG_DATABASE}"')


def empty_tables(settings: Settings) -> None:
    with write_session(settings) as session:
        for table in reversed(models.Base.metadata.sorted_tables):
            session.execute(delete(table))


def add_design(settings: Settings) -> tuple[uuid.UUID, uuid.UUID]:
    """A project with the reference design: (project id, design id)."""
    with write_session(settings) as session:
        project = models.Project(name=f"test-{uuid.uuid4().hex[:8]}")
        session.add(project)
        session.flush()
        design, _ = repository.get_or_create_design(session=session, project_id=project.id,
                                                    design=reference_design())
        return project.id, design.id


def ltca_dataset(settings: Settings) -> tuple[uuid.UUID, uuid.UUID, uuid.UUID]:
    """(project, design, dataset): the built-in LTCA of the reference design, uploaded."""
    from solver.ltca.builtin import generate_ltca
    from solver.ltca.format import dumps_csv, loads

    project_id, design_id = add_design(settings)
    text = dumps_csv(generate_ltca(reference_design(), [300.0]))
    with write_session(settings) as session:
        row, _ = repository.get_or_create_ltca_dataset(
            session=session, design=session.get_one(models.Design, design_id),
            raw=text.encode("utf-8"), data=loads(text, reference_design()), file_format="csv",
            source_tool="hypodyn built-in", source_version="test", notes="")
        return project_id, design_id, row.id


def nltv_spec(*, n_runs: int = 8, n: int = 4, mode: str = "independent",
              direction: str = "both", mesh: str = "builtin", record_cycles: int = 8,
              start_hz: float = 600.0, stop_hz: float = 3000.0) -> dict[str, Any]:
    """An NLTV study of ``n_runs`` runs (a list space over damping and torque) of ``n`` points."""
    return {
        "name": "worker-test",
        "mesh": {"kind": mesh},
        "analysis": {"kind": "nltv", "record_cycles": record_cycles,
                     "sweep": {"start_hz": start_hz, "stop_hz": stop_hz, "n": n, "mode": mode,
                               "direction": direction}},
        "space": {"kind": "list", "parameters": {
            "damping.mesh_ratio": [0.03 + 0.005 * i for i in range(n_runs)],
            "operating.pinion_torque": [200.0 + 20.0 * i for i in range(n_runs)]}},
    }


def torque_study_spec(torques: tuple[float, ...] = (200.0, 400.0), n: int = 2,
                      record_cycles: int = 8) -> dict[str, Any]:
    """An NLTV study of the reference design at several torques (nothing else varied), built-in
    LTCA multi-point mesh, ``n`` mesh frequencies from 500 to 1750 Hz: durability's input."""
    return {
        "name": "torques", "mesh": {"kind": "builtin"},
        "analysis": {"kind": "nltv", "record_cycles": record_cycles,
                     "sweep": {"start_hz": 500.0, "stop_hz": 1750.0, "n": n}},
        "space": {"kind": "list", "parameters": {"operating.pinion_torque": list(torques)}},
    }


def wait_for_study(settings: Settings, study_id: uuid.UUID, timeout: float = 60.0,
                   states: tuple[str, ...] = ("completed", "failed", "cancelled")) -> str:
    """Poll until the study reaches one of ``states``; its state (AssertionError on timeout)."""
    deadline = time.monotonic() + timeout
    while True:
        with session_factory(settings)() as session:
            state = session.get_one(models.Study, study_id).state
        if state in states:
            return state
        assert time.monotonic() < deadline, f"study still {state} after {timeout} s"
        time.sleep(0.05)


def count(settings: Settings, model: Any, **where: Any) -> int:
    with session_factory(settings)() as session:
        query = select(func.count()).select_from(model)
        for name, value in where.items():
            query = query.where(getattr(model, name) == value)
        return int(session.scalar(query) or 0)


def runs_of(settings: Settings, study_id: uuid.UUID) -> list[models.Run]:
    with session_factory(settings)() as session:
        return list(session.scalars(select(models.Run).where(models.Run.study_id == study_id)
                                    .order_by(models.Run.index)))


def assert_exactly_once(settings: Settings, study_id: uuid.UUID, points_per_run: int) -> None:
    """Every run succeeded with each of its points stored once, tooth histories verified."""
    from service.db.arrays import load_array

    runs = runs_of(settings, study_id)
    assert [r.state for r in runs] == ["succeeded"] * len(runs), [(r.state, r.error)
                                                                    for r in runs]
    with session_factory(settings)() as session:
        rows = session.execute(select(models.RunPoint.run_id, models.RunPoint.direction,
                                      models.RunPoint.point_index).join(models.Run).where(
            models.Run.study_id == study_id)).all()
        assert len(rows) == len(runs) * points_per_run
        assert len(set(rows)) == len(rows)
        for run in runs:
            assert run.points_done == run.points_total == points_per_run
            assert run.chunks_done == run.chunks_total
        blobs = session.scalars(select(models.ArrayBlob).join(
            models.ToothHistory, models.ToothHistory.blob_id == models.ArrayBlob.id).join(
            models.Run).where(models.Run.study_id == study_id)).all()
        assert blobs, "no tooth histories stored"
        for blob in blobs:
            assert load_array(blob).shape[1] == 4  # checksum verified on load


def project_root() -> Path:
    return Path(__file__).resolve().parents[2]
