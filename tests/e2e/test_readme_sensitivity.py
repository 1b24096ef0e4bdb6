"""The README's sensitivity block, run verbatim by bash against a real ``hypodyn serve``
(embedded, SQLite) from a fresh folder (the repository's ``docs/`` and ``solver/`` beside it):
a Saltelli study submitted with ``--wait``, its Sobol' indices printed and plotted, its runs
exported as Optuna trials and read back with optuna."""

from __future__ import annotations

import re
from pathlib import Path

import optuna
import pytest

from tests.kit.readme import UUID, readme_block, run_block
from tests.kit.servers import embedded_server

pytestmark = pytest.mark.e2e

MARKER = "<!-- sensitivity:bash -->"
#: 48 LTI runs of 20 points on one worker thread and the commands (measured ~11 s).
BLOCK_TIMEOUT_S = 180
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_readme_sensitivity_block_runs_as_written(tmp_path: Path) -> None:
    block = readme_block(MARKER)
    with embedded_server(tmp_path / "server") as server:
        done = run_block(block, tmp_path, server=server.url, token=server.tenant().token,
                         timeout_s=BLOCK_TIMEOUT_S, columns=100)
    out, work = done.stdout, tmp_path / "work"  # where run_block ran it
    assert "saltelli indices of max_dte_rms: 48 runs, 95% confidence" in out
    for path in ("operating.pinion_torque", "damping.mesh_ratio"):
        assert re.search(rf"│ {re.escape(path)}\s+│", out), out
    assert "second-order indices" in out
    assert (work / "sobol.png").read_bytes().startswith(PNG_MAGIC)
    assert "wrote 48 trials (48 complete)" in " ".join(done.stderr.split())
    [name] = optuna.get_all_study_names(storage=f"sqlite:///{work / 'optuna.db'}")
    assert re.fullmatch(rf"sensitivity of DTE to torque and mesh damping \({UUID}\)", name)
    study = optuna.load_study(study_name=name, storage=f"sqlite:///{work / 'optuna.db'}")
    assert study.metric_names == ["max_dte_rms", "max_dynamic_factor"]
    trials = study.get_trials()
    assert len(trials) == 48
    assert all(t.state == optuna.trial.TrialState.COMPLETE and len(t.values) == 2
               for t in trials)
    assert all(50 <= t.params["operating.pinion_torque"] <= 300 for t in trials)
