"""README blocks run as written: the fenced bash block after a marker comment, run by bash in a
fresh folder that sees the repository's ``docs/`` and ``solver/`` (as the README's commands
are run from the repository root) against a running server."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tests.e2e.procs import hypodyn_env
from tests.kit import ROOT

#: A study, run or project id as the commands print it.
UUID = r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}"


def readme_block(marker: str) -> str:
    """The fenced bash block right after ``marker`` in README.md."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert text.count(marker) == 1, f"README.md must hold {marker} once"
    after = text.split(marker, 1)[1]
    opening, body = after.lstrip("\n").split("\n", 1)
    assert opening == "```bash", f"{marker} must be followed by a ```bash block"
    return body.split("\n```", 1)[0] + "\n"


def run_block(block: str, tmp: Path, *, server: str, token: str, timeout_s: float,
              columns: int = 200) -> subprocess.CompletedProcess[str]:
    """``block`` run by ``bash -euo pipefail`` in the fresh folder ``tmp / "work"`` with
    ``HYPODYN_SERVER`` and ``HYPODYN_TOKEN`` set; asserts it exited 0 (showing its output)."""
    work = tmp / "work"
    work.mkdir()
    for name in ("docs", "solver"):
        (work / name).symlink_to(ROOT / name)
    env = hypodyn_env(HYPODYN_SERVER=server, HYPODYN_TOKEN=token, PYTHONPATH=str(ROOT),
                      COLUMNS=str(columns),
                      PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=work, env=env,
                          capture_output=True, text=True, timeout=timeout_s, check=False)
    assert done.returncode == 0, f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}"
    return done
