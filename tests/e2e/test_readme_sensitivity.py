"""The README's sensitivity block, run verbatim by bash against a real ``hypodyn serve``
(embedded, SQLite) from a fresh folder (the repository's ``docs/`` and ``solver/`` beside it):
a Saltelli study submitted with ``--wait``, its Sobol' indices printed and plotted, its runs
exported as Optuna trials and read back with optuna."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import optuna
import pytest

from tests.e2e.procs import hypodyn_env
from tests.e2e.test_readme_quickstart import UUID, readme_block
from tests.kit import ROOT
from tests.kit.servers import embedded_server

pytestmark = pytest.mark.e2e

MARKER = "<!-- sensitivity:bash -->"
#: 48 LTI runs of 20 points on one worker thread and the commands (measured ~11 s).
BLOCK_TIMEOUT_S = 180
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_readme_sensitivity_block_runs_as_written(tmp_path: Path) -> None:
    block = readme_block(MARKER)
    with embedded_server(tmp_path / "server") as server:
        work = tmp_path / "work"
        work.mkdir()
        for name in ("docs", "solver"):
            (work / name).symlink_to(ROOT / name)
        env = hypodyn_env(HYPODYN_SERVER=server.url, HYPODYN_TOKEN=server.tenant().token,
                          PYTHONPATH=str(ROOT), COLUMNS="100",
                          PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
        done = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=work, env=env,
                              capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S,
                              check=False)
    assert done.returncode == 0, f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}"
    out = done.stdout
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
