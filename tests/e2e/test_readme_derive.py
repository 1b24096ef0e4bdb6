"""The README's derive block, run verbatim by bash against a real ``hypodyn serve`` (embedded,
SQLite) from a fresh folder (the repository's ``docs/`` and ``solver/`` beside it): the quick
start study, a study derived from it with one more torque (its two unchanged runs reused, one
computed), and one derived from that with another backlash (every run computed)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from service.client import HypodynClient
from tests.kit.readme import UUID, readme_block, run_block
from tests.kit.servers import embedded_server

pytestmark = pytest.mark.e2e

MARKER = "<!-- derive-workflow:bash -->"
#: 2 + 1 + 3 NLTV runs of 5 points on one worker thread and the commands (measured ~25 s).
BLOCK_TIMEOUT_S = 240


def test_readme_derive_block_runs_as_written(tmp_path: Path) -> None:
    block = readme_block(MARKER)
    with embedded_server(tmp_path / "server") as server:
        tenant = server.tenant()
        done = run_block(block, tmp_path, server=server.url, token=tenant.token,
                         timeout_s=BLOCK_TIMEOUT_S)
        lines = done.stdout.splitlines()
        (title,) = [line for line in lines if "quick start: two torques" in line]
        match = re.fullmatch(rf"study ({UUID}) \(quick start: two torques\): completed",
                             title.strip())
        (parent,) = [line for line in lines if line.startswith("derived from study ")]
        assert match, title
        wider, study = match[1], parent.removeprefix("derived from study ")
        assert re.fullmatch(UUID, study), parent
        last = lines[-1]
        assert re.fullmatch(UUID, last), last
        with HypodynClient(server.url, tenant.token) as hd:
            parents = {r["id"]: r for r in hd.runs(study)}
            runs = hd.runs(wider)
            assert [r["parameters"]["operating.pinion_torque"] for r in runs] == [150, 300, 450]
            assert [parents[r["reused_from"]]["parameters"] for r in runs[:2]] == [
                r["parameters"] for r in runs[:2]]
            assert runs[2]["reused_from"] is None and runs[2]["attempts"] == 1
            for run in runs[:2]:
                assert run["attempts"] == 0 and run["summary"] == parents[run["reused_from"]][
                    "summary"]
            backlash = hd.study(last)
            assert backlash["parent_id"] == wider and backlash["name"] == "backlash 120 µm"
            assert backlash["state"] == "completed" and backlash["n_runs"] == 3
            assert backlash["spec"]["space"]["parameters"]["backlash"] == [1.2e-4] * 3
            assert all(r["reused_from"] is None and r["attempts"] == 1
                       for r in hd.runs(last))
