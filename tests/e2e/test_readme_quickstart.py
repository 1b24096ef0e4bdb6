"""The README's "Service in three minutes" block, run verbatim by bash in a fresh folder (the
repository's ``docs/`` and ``solver/`` beside it, no data folder, no ``HYPODYN_*`` setting):
create a project and a token, serve in the background, submit the example study with
``--wait``, status, results, the web UI's login page."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.e2e.procs import free_port, hypodyn_env
from tests.kit import ROOT
from tests.kit.readme import UUID, readme_block

pytestmark = pytest.mark.e2e

MARKER = "<!-- service-quickstart:bash -->"
#: The whole block on 2 cores: start-up, 2 runs × 5 points, shut-down (measured ~15 s).
BLOCK_TIMEOUT_S = 120


def test_readme_service_quickstart_runs_as_written(tmp_path: Path) -> None:
    block = readme_block(MARKER)
    for name in ("docs", "solver"):  # the repository's relative paths, outputs land here
        (tmp_path / name).symlink_to(ROOT / name)
    port = free_port()
    env = hypodyn_env(PORT=str(port), PYTHONPATH=str(ROOT),
                      PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    started = time.monotonic()
    proc = subprocess.Popen(["bash", "-euo", "pipefail", "-c", block], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=BLOCK_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
        else:  # the block's own `kill $SERVER` stops the server; anything left goes now
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    elapsed = time.monotonic() - started
    log = (tmp_path / "serve.log").read_text() if (tmp_path / "serve.log").exists() else ""
    assert proc.returncode == 0, f"stdout:\n{out}\nstderr:\n{err}\nserve.log:\n{log}"
    assert elapsed < 60, f"the quick start took {elapsed:.0f} s"

    data = tmp_path / "hypodyn-data"
    assert (data / "hypodyn.db").is_file()
    assert f"hypodyn: created data folder {data}" in err  # create-project says so
    assert err.count(f"hypodyn: data folder {data}, database {data / 'hypodyn.db'}") == 2
    lines = out.splitlines()
    assert re.fullmatch(UUID, lines[0]), lines[0]  # create-project: the project id
    assert lines[1].startswith('{"status":"ok"')  # /health, once the server is up
    # submit's stdout went into $STUDY: the status table names the study and its state
    (title,) = [line for line in lines if "quick start: two torques" in line]
    study = re.search(UUID, title)
    assert study and title.strip() == f"study {study[0]} (quick start: two torques): completed"
    assert "runs   ━" in err and "10/10" in err  # submit's progress bars, on stderr
    points = [line for line in lines if re.match(r"│\s+[01] │ independent │", line)]
    assert len(points) == 10 and all("periodic" in line for line in points), out
    assert lines[-1] == "/ui/login: 200"
