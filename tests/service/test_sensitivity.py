"""The sensitivity layer without physics: Saltelli and Morris spaces sampled by the DOE
methods (SALib), analysed by service.sensitivity.analyze; validation messages of the spaces."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from service.doe import DOE_METHODS
from service.sensitivity import NotASensitivityStudy, analyze
from service.studies import expand_space
from service.study_spec import SpaceSpec, StudySpec, spec_error_text
from tests.kit.studies import spec

pytestmark = pytest.mark.unit

#: Three float design fields standing for the Ishigami inputs x1, x2, x3 (any paths do).
PATHS = ("backlash", "damping.mesh_ratio", "operating.pinion_torque")
PI = float(np.pi)


def ishigami(x: np.ndarray, a: float = 7.0, b: float = 0.1) -> np.ndarray:
    out: np.ndarray = (np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2
                       + b * x[:, 2] ** 4 * np.sin(x[:, 0]))
    return out


def ishigami_space(**fields: Any) -> SpaceSpec:
    return SpaceSpec.model_validate({
        "parameters": {p: {"low": -PI, "high": PI} for p in PATHS}, "seed": 12345, **fields})


def test_ishigami_sobol_indices_within_salib_confidence_intervals() -> None:
    space = ishigami_space(kind="saltelli", n=1024)
    assert space.second_order is True and space.size == 1024 * 8
    x = DOE_METHODS["saltelli"].sample(space)
    assert x.shape == (8192, 3)
    result = analyze(space, x, ishigami(x))
    s1 = [result.per_parameter[p]["S1"] for p in PATHS]
    st = [result.per_parameter[p]["ST"] for p in PATHS]
    for value, conf, known in zip(s1, [result.per_parameter[p]["S1_conf"] for p in PATHS],
                                  (0.314, 0.442, 0.0), strict=True):
        assert value is not None and conf is not None
        assert abs(value - known) <= conf, (value, conf, known)
    for value, conf, known in zip(st, [result.per_parameter[p]["ST_conf"] for p in PATHS],
                                  (0.558, 0.442, 0.244), strict=True):
        assert value is not None and conf is not None
        assert abs(value - known) <= conf, (value, conf, known)
    assert result.second_order is not None
    assert [pair["parameters"] for pair in result.second_order] == [
        [PATHS[0], PATHS[1]], [PATHS[0], PATHS[2]], [PATHS[1], PATHS[2]]]
    s13 = result.second_order[1]  # x1 x x3 carry the whole interaction: 0.558 - 0.314
    assert abs(s13["S2"] - 0.244) <= s13["S2_conf"]


def test_saltelli_rows_are_the_runs_in_order_and_reproducible() -> None:
    space = ishigami_space(kind="saltelli", n=8, second_order=False)
    assert space.size == 8 * 5
    rows = expand_space(space)
    x = DOE_METHODS["saltelli"].sample(space)
    assert [[r[p] for p in PATHS] for r in rows] == x.tolist()
    assert np.array_equal(x, DOE_METHODS["saltelli"].sample(space))
    # Saltelli's block of d + 2 rows: A, then A with column i from B, ..., then B
    block = x[:5]
    assert np.array_equal(block[1, 1:], block[0, 1:]) and block[1, 0] == block[4, 0]
    result = analyze(space, x, ishigami(x))
    assert result.second_order is None
    assert set(result.per_parameter[PATHS[0]]) == {"S1", "S1_conf", "ST", "ST_conf"}


def test_morris_shape_and_indices() -> None:
    space = ishigami_space(kind="morris", trajectories=20)
    assert space.levels == 4 and space.size == 20 * 4
    x = DOE_METHODS["morris"].sample(space)
    assert x.shape == (80, 3)
    # each trajectory of d + 1 rows moves one parameter at a time
    steps = np.count_nonzero(np.diff(x.reshape(20, 4, 3), axis=1), axis=2)
    assert np.all(steps == 1)
    result = analyze(space, x, ishigami(x))
    assert result.method == "morris" and result.parameters == list(PATHS)
    stats = result.per_parameter
    assert set(stats[PATHS[0]]) == {"mu", "mu_star", "sigma", "mu_star_conf"}
    for p in PATHS:
        mu, mu_star = stats[p]["mu"], stats[p]["mu_star"]
        assert mu is not None and mu_star is not None and mu_star >= abs(mu)
    optimal = ishigami_space(kind="morris", trajectories=8, optimal_trajectories=4)
    assert optimal.size == 16 and DOE_METHODS["morris"].sample(optimal).shape == (16, 3)


def test_analysis_needs_a_sensitivity_space_and_matching_outputs() -> None:
    lhs = ishigami_space(kind="lhs", n=8)
    with pytest.raises(NotASensitivityStudy, match="this space is 'lhs'"):
        analyze(lhs, np.zeros((8, 3)), np.zeros(8))
    space = ishigami_space(kind="saltelli", n=4)
    with pytest.raises(ValueError, match="the space has 32 samples, got 31 outputs"):
        analyze(space, np.zeros((31, 3)), np.zeros(31))


BOUNDS = {"backlash": {"low": 1e-4, "high": 2e-4}}
BAD_SPACES: list[tuple[dict[str, Any], str]] = [
    ({"kind": "saltelli", "n": 12, "parameters": BOUNDS},
     "space.n: saltelli needs n a power of two (got 12; use 8 or 16)"),
    ({"kind": "saltelli", "parameters": BOUNDS}, "space: n is required with kind 'saltelli'"),
    ({"kind": "saltelli", "n": 4, "levels": 4, "parameters": BOUNDS},
     "space: levels is only used with morris, not 'saltelli'"),
    ({"kind": "morris", "parameters": BOUNDS},
     "space: trajectories is required with kind 'morris'"),
    ({"kind": "morris", "trajectories": 4, "levels": 5, "parameters": BOUNDS},
     "space.levels: levels must be an even number of at least 2 (got 5); SALib's Morris "
     "design is biased for odd levels"),
    ({"kind": "morris", "trajectories": 1, "parameters": BOUNDS},
     "space.trajectories: needs at least 2 trajectories (got 1)"),
    ({"kind": "morris", "trajectories": 4, "optimal_trajectories": 6, "parameters": BOUNDS},
     "space: optimal_trajectories (6) must be between 2 and trajectories (4)"),
    ({"kind": "morris", "trajectories": 4, "second_order": True, "parameters": BOUNDS},
     "space: second_order is only used with saltelli, not 'morris'"),
    ({"kind": "morris", "trajectories": 4, "parameters": {
        "teeth.pinion": {"low": 9, "high": 13}}},
     "space: morris needs real-valued fields; teeth.pinion is an integer field (use "
     "saltelli, or a grid of whole numbers)"),
    ({"kind": "grid", "trajectories": 4, "parameters": {"backlash": [1e-4]}},
     "space: trajectories is only used with morris, not 'grid'"),
    ({"kind": "saltelli", "n": 4096, "parameters": {
        **BOUNDS, "damping.mesh_ratio": {"low": 0.01, "high": 0.05}}},
     "space: the space has 24576 points, more than 10000"),
]


@pytest.mark.parametrize("space,message", BAD_SPACES, ids=[m[:40] for _, m in BAD_SPACES])
def test_bad_sensitivity_spaces_name_the_field(space: dict[str, Any], message: str) -> None:
    with pytest.raises(ValidationError) as err:
        StudySpec.model_validate(spec(space))
    assert spec_error_text(err.value) == message


def test_optuna_trials_of_a_grid_study_and_a_failed_run() -> None:
    import optuna

    from service.cli.analytics import optuna_trials

    space = {"kind": "grid", "parameters": {"operating.pinion_torque": [100.0, 300.0, 200.0],
                                            "teeth.pinion": [11]}}
    rows = [{"run_id": f"r{i}", "index": i, "state": state,
             "param.operating.pinion_torque": torque, "param.teeth.pinion": 11,
             "max_dte_rms": dte}
            for i, (state, torque, dte) in enumerate([
                ("succeeded", 100.0, 1e-6), ("failed", 300.0, None),
                ("succeeded", 200.0, None), ("succeeded", 200.0, 2e-6)])]
    trials = optuna_trials(space, rows, ["max_dte_rms"])
    complete, failed = optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL
    assert [t.state for t in trials] == [complete, failed, failed, complete]
    assert [t.values for t in trials] == [[1e-6], None, None, [2e-6]]
    assert trials[2].user_attrs == {"hypodyn_run_id": "r2", "hypodyn_index": 2,
                                    "hypodyn_state": "succeeded",
                                    "missing_kpis": ["max_dte_rms"]}
    torque = trials[0].distributions["operating.pinion_torque"]
    assert isinstance(torque, optuna.distributions.FloatDistribution)
    assert (torque.low, torque.high) == (100.0, 300.0)
    assert trials[1].params == {"operating.pinion_torque": 300.0, "teeth.pinion": 11.0}
    teeth = trials[0].distributions["teeth.pinion"]
    assert isinstance(teeth, optuna.distributions.FloatDistribution)
    assert (teeth.low, teeth.high) == (11.0, 11.0)


def test_export_without_optuna_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from typer.testing import CliRunner

    from service.cli.main import app

    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna raises ImportError
    done = CliRunner().invoke(app, ["export", "some-study", "--optuna", "sqlite:///x.db",
                                    "--server", "http://127.0.0.1:9", "--token", "t"])
    assert done.exit_code == 2
    assert ("error: optuna is not installed: pip install 'hypodyn[optuna]'"
            in " ".join(done.output.split()))
