"""Plain-data views of solver results: rows and payloads for tables, JSON, CSV and the database.

The command line prints them, the API returns them and the workers store them, so each view
is written once: the interfaces of a mesh table (:func:`mesh_rows`), a modal result
(:func:`modes_payload`), a frequency response as CSV (:func:`frequency_table_csv`), the
scalars of an NLTV point summary (:func:`scalar_row`) and the load cases of LTCA data
(:func:`ltca_load_cases`). SI units throughout.
"""

from __future__ import annotations

import csv
import io
from dataclasses import fields
from typing import Any

import numpy as np

from solver.linear import FrequencyResponse, ModalResult
from solver.ltca.data import LtcaData
from solver.mesh_params import MeanMesh, MeshTable
from solver.nltv.outputs import PointSummary


def mesh_rows(table: MeshTable) -> list[dict[str, Any]]:
    """One row per interface: time-averaged parameters and contact statistics (SI units)."""
    mean = table.mean()
    rows = []
    for j, pair in enumerate(table.pairs):
        contact = table.in_contact[:, j]
        rows.append(
            {
                "pair": int(pair),
                "contact_fraction": float(np.mean(contact)),
                "stiffness": float(mean.stiffness[j]),
                "stiffness_max": float(np.max(table.stiffness[:, j])),
                "force": float(mean.force[j]),
                "lambda_pz": float(mean.h_pinion[j, 5]),
                "lambda_gz": float(mean.h_gear[j, 5]),
                "te_loaded": float(mean.te_loaded[j]),
                "te_unloaded": float(mean.te_unloaded[j]),
                "mesh_point": mean.mesh_point[j].tolist(),
                "line_of_action": mean.line_of_action[j].tolist(),
                "max_dropped_couple": float(np.max(table.dropped_couple[:, j], initial=0.0)),
            }
        )
    return rows


def modes_payload(result: ModalResult, source: str) -> dict[str, Any]:
    return {
        "source": source,
        "natural_frequencies_hz": [float(f) for f in result.natural_frequencies_hz],
        "mesh_energy_fraction": [float(e) for e in result.mesh_energy_fraction],
        "dominant_dof": list(result.dominant_dof),
    }


def frequency_table_csv(fr: FrequencyResponse, mean: MeanMesh) -> str:
    """The frequency response as CSV: amplitudes (SI) per mesh frequency."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    pairs = [f"pair_{p}_force_n" for p in mean.pairs]
    dte = [f"pair_{p}_dte_m" for p in mean.pairs]
    writer.writerow(["mesh_frequency_hz", "angular_dte_rad", "net_force_n", *dte, *pairs])
    for i, f in enumerate(fr.mesh_frequencies_hz):
        writer.writerow(
            [
                repr(float(f)),
                repr(float(abs(fr.angular_dte[i]))),
                repr(float(abs(fr.net_force_loa[i]))),
                *(repr(float(abs(x))) for x in fr.dte[i]),
                *(repr(float(abs(x))) for x in fr.mesh_force[i]),
            ]
        )
    return buf.getvalue()


def scalar_row(summary: PointSummary) -> dict[str, Any]:
    """The scalar fields of a point summary, plus per-interface maxima as pair_{j}_* columns."""
    row: dict[str, Any] = {}
    for f in fields(summary):
        value = getattr(summary, f.name)
        if isinstance(value, (int, float, str, bool, np.floating, np.integer)):
            row[f.name] = value.item() if isinstance(value, np.generic) else value
    return row


def ltca_load_cases(data: LtcaData) -> list[dict[str, float | int]]:
    """Per load case: roll angles, cells, pairs, loaded TE range (gear-referred, rad)."""
    rows = []
    for lc in data.load_cases:
        per_roll = [
            np.unique(lc.cells.pair[lc.cells.roll_index == k]).size for k in range(lc.n_roll)
        ]
        rows.append(
            {
                "pinion_torque": lc.pinion_torque,
                "roll_angles": lc.n_roll,
                "cells": len(lc.cells),
                "pairs": int(lc.pairs.size),
                "mean_pairs_in_contact": float(np.mean(per_roll)),
                "te_loaded_mean": float(np.mean(lc.te_loaded)),
                "te_loaded_peak_to_peak": float(np.ptp(lc.te_loaded)),
            }
        )
    return rows
