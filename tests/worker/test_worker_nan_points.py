"""A non-finite solver value is stored as NULL on both databases (SQLite cannot hold NaN)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from sqlalchemy import select

from service.db import models
from service.db.session import session_factory, write_session
from service.settings import Settings
from worker.chunk import _store_points
from worker.compute import PointRow

pytestmark = pytest.mark.integration

COLUMNS: dict[str, Any] = {
    "status": "periodic", "period": 1, "dte_rms": 1e-6, "dte_peak_to_peak": 3e-6,
    "angular_dte_rms": 1e-5, "angular_dte_peak_to_peak": 3e-5, "mean_force": 0.0,
    "dynamic_force_rms": 10.0, "dynamic_force_peak_to_peak": 30.0,
    "dynamic_factor": math.nan,              # K_v is undefined at zero mean force
    "max_pair_force": 5.0, "regime": "no_impact", "separation_fraction": 0.0,
}


def test_nan_summary_is_stored_as_null(db: Settings, submit: Any) -> None:
    study_id = submit(db, {"mesh": {"kind": "constant"},
                           "analysis": {"kind": "lti",
                                        "sweep": {"start_hz": 100, "stop_hz": 200, "n": 2}}},
                      dispatch=False)
    with write_session(db) as session:
        run = session.scalars(select(models.Run).where(models.Run.study_id == study_id)).one()
        _store_points(session, run.id, [PointRow("lti", 0, 100.0, dict(COLUMNS),
                                                 {"harmonics": [math.inf, 1.0]})])
        run_id = run.id
    with session_factory(db)() as session:
        point = session.scalars(select(models.RunPoint).where(
            models.RunPoint.run_id == run_id)).one()
        assert point.dynamic_factor is None
        assert point.dte_rms == 1e-6
        assert point.extra == {"harmonics": [None, 1.0]}
