"""``hypodyn serve --workers N``: refused where one process must own the database and the
worker pool (embedded mode), before anything starts."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from service.cli.main import app as cli

pytestmark = pytest.mark.unit


@pytest.mark.parametrize("env", [
    {},  # embedded: SQLite and the in-process pool
    {"HYPODYN_BROKER_URL": "redis://127.0.0.1:6379/15"},  # a broker, but SQLite
])
def test_several_server_processes_need_distributed_mode(tmp_path: Path, env: dict[str, str]
                                                        ) -> None:
    runner = CliRunner(env={"HYPODYN_DATA_DIR": str(tmp_path), "HYPODYN_DATABASE_URL": None,
                            "HYPODYN_BROKER_URL": None, **env})
    result = runner.invoke(cli, ["serve", "--workers", "2", "--port", "1"])
    assert result.exit_code == 2
    assert "several server processes need distributed mode" in " ".join(result.output.split())
    assert list(tmp_path.iterdir()) == []  # nothing migrated, nothing started
