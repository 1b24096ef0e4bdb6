"""Bounded waits on studies and the exactly-once check of the worker tests."""

from __future__ import annotations

import time
import uuid
from typing import Any

from sqlalchemy import select

from service.db import models
from service.db.session import session_factory
from service.settings import Settings
from tests.kit.databases import runs_of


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


def wait_for_state(client: Any, path: str, done: tuple[str, ...], timeout: float,
                   poll: float = 0.05) -> dict[str, Any]:
    """GET ``path`` with ``client`` (an httpx or test client) until its ``state`` is one of
    ``done``; the body (AssertionError naming the last body after ``timeout`` s)."""
    deadline = time.monotonic() + timeout
    while True:
        body: dict[str, Any] = client.get(path).json()
        if body["state"] in done:
            return body
        assert time.monotonic() < deadline, body
        time.sleep(poll)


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
