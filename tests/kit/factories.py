"""Test data: designs, LTCA files from the built-in LTCA, and stored results."""

from __future__ import annotations

import copy
import uuid
from functools import cache
from typing import Any

import numpy as np

from service.db.arrays import store_array
from service.db.models import Run, RunPoint, Study, ToothHistory
from service.db.session import write_session
from service.settings import Settings
from solver.ltca.builtin import generate_ltca
from solver.ltca.format import dumps_csv, dumps_json
from solver.reference import reference_design, reference_design_dict


def design_body(**changes: Any) -> dict[str, Any]:
    """The reference design as JSON, with top-level ``changes``."""
    body = copy.deepcopy(reference_design_dict())
    body.update(changes)
    return body


@cache
def ltca_csv(torques: tuple[float, ...] = (300.0,)) -> str:
    return dumps_csv(generate_ltca(reference_design(), list(torques)))


@cache
def ltca_json(torques: tuple[float, ...] = (300.0,)) -> str:
    return dumps_json(generate_ltca(reference_design(), list(torques)))


POINT_DEFAULTS: dict[str, Any] = {
    "status": "periodic", "period": 1, "dte_rms": 1e-6, "dte_peak_to_peak": 3e-6,
    "angular_dte_rms": 1e-5, "angular_dte_peak_to_peak": 3e-5, "mean_force": 7000.0,
    "dynamic_force_rms": 500.0, "dynamic_force_peak_to_peak": 1500.0, "dynamic_factor": 1.2,
    "max_pair_force": 5000.0, "regime": "no_impact", "separation_fraction": 0.0,
    "extra": {"slot_force_max": [1.0, 2.0]}}


def insert_results(settings: Settings, project_id: Any, design_id: Any,
                   peaks: list[list[float]], nan_point: bool = False) -> tuple[uuid.UUID,
                                                                              list[uuid.UUID]]:
    """A finished study with one run per entry of ``peaks``: the run's points have those
    dte_peak_to_peak values (m) at 1000, 2000, … Hz; point 0 of each run has tooth histories
    of pairs 0 and 1. ``nan_point``: also a point whose dynamic factor is NaN (PostgreSQL)."""
    with write_session(settings) as session:
        study = Study(project_id=project_id, design_id=uuid.UUID(str(design_id)),
                      name="stored", spec={},
                      state="completed", n_runs=len(peaks))
        session.add(study)
        session.flush()
        run_ids = []
        for i, run_peaks in enumerate(peaks):
            run = Run(study_id=study.id, index=i, parameters={"backlash": 1e-4 * (i + 1)},
                      state="succeeded", points_total=len(run_peaks),
                      points_done=len(run_peaks))
            session.add(run)
            session.flush()
            run_ids.append(run.id)
            for k, peak in enumerate(run_peaks):
                session.add(RunPoint(run_id=run.id, direction="independent", point_index=k,
                                     mesh_frequency_hz=1000.0 * (k + 1),
                                     **{**POINT_DEFAULTS, "dte_peak_to_peak": peak}))
            if nan_point:
                session.add(RunPoint(run_id=run.id, direction="up", point_index=0,
                                     mesh_frequency_hz=1000.0,
                                     **{**POINT_DEFAULTS, "dte_peak_to_peak": 0.0,
                                        "dynamic_factor": float("nan")}))
            for pair in (0, 1):
                t = np.linspace(0.0, 1e-3, 50)
                samples = np.column_stack([t, t * 100.0, 1000.0 + pair + t, 900.0 + t])
                blob = store_array(session, samples, units="s, rad, N, N")
                session.add(ToothHistory(run_id=run.id, direction="independent", point_index=0,
                                         pair=pair, mesh_frequency_hz=1000.0, blob_id=blob.id))
        return study.id, run_ids
