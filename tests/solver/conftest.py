"""Shared fixtures: the reference design and small hand-built LTCA data sets."""

from __future__ import annotations

import numpy as np
import pytest

from solver.design import Design
from solver.ltca.data import ContactCells, LtcaData, LtcaLoadCase
from solver.reference import reference_design

#: The reference design's drive-side line of action and mesh point (gear frame).
REF_LOA = np.array([0.433904, 0.882777, 0.180090])
REF_POINT = np.array([0.091105, 0.012804, 0.020])


@pytest.fixture(scope="session")
def design() -> Design:
    return reference_design()


def random_load_case(
    rng: np.random.Generator,
    n_pinion: int,
    torque: float,
    n_roll: int = 6,
    pairs: tuple[int, ...] = (-1, 0, 1),
    cells_per_pair: int = 7,
) -> LtcaLoadCase:
    """Cells scattered around the reference mesh point, normals a few degrees off the
    reference line of action (not conjugate), random positive forces. For algebraic identities."""
    pitch = 2 * np.pi / n_pinion
    roll = np.arange(n_roll) * pitch / n_roll
    rows = [(k, j) for k in range(n_roll) for j in pairs for _ in range(cells_per_pair)]
    n = len(rows)
    normal = REF_LOA + 0.05 * rng.standard_normal((n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    te_loaded = 1e-4 + 1e-6 * rng.standard_normal(n_roll)
    te0 = te_loaded[:, None] * (0.2 + 0.5 * rng.random((n_roll, len(pairs))))
    return LtcaLoadCase(
        pinion_torque=torque,
        roll_angles=roll,
        te_loaded=te_loaded,
        pairs=np.array(pairs),
        te_unloaded=te0,
        cells=ContactCells(
            roll_index=np.array([r[0] for r in rows]),
            pair=np.array([r[1] for r in rows]),
            flank=np.zeros(n, dtype=int),
            position=REF_POINT + 0.01 * rng.standard_normal((n, 3)),
            normal=normal,
            force=torque * 10 * rng.random(n),
        ),
    )


@pytest.fixture()
def random_ltca(design: Design) -> LtcaData:
    rng = np.random.default_rng(20130415)
    return LtcaData(
        design.teeth.pinion, design.teeth.gear, (random_load_case(rng, design.teeth.pinion, 300.0),)
    )
