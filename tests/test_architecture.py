"""The architecture holds: the import-linter contracts of ``.importlinter`` pass on the tree,
they fail on a tree with a back-import (so a future one fails CI), and the command line starts
without the heavy stacks (docs/architecture.md)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.kit import ROOT

pytestmark = pytest.mark.unit

#: Packages the layers contract covers.
PACKAGES = ("solver", "service", "worker")
#: What importing the command line must not load (each costs 0.1–1 s at start-up).
HEAVY = ("scipy", "numba", "matplotlib", "sqlalchemy", "celery", "pydantic", "numpy", "httpx",
         "pyarrow", "fastapi")


def _lint_imports(tree: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` with the repository's contracts on the packages under ``tree``."""
    script = Path(sys.executable).with_name("lint-imports")
    return subprocess.run([str(script), "--config", str(ROOT / ".importlinter"), "--no-cache"],
                          cwd=tree, capture_output=True, text=True, timeout=300, check=False,
                          env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"})


def test_the_import_contracts_hold() -> None:
    result = _lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Contracts: 4 kept, 0 broken." in result.stdout, result.stdout


def test_a_back_import_breaks_the_contracts(tmp_path: Path) -> None:
    """A copy of the tree with three wrong imports: the service importing the worker inside a
    function, a service module importing the command line, and the solver importing a
    database package. Each is named in lint-imports' report."""
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    (tmp_path / "service" / "shortcut.py").write_text(
        "def run() -> None:\n    from worker import jobs  # noqa: F401\n", encoding="utf-8")
    (tmp_path / "service" / "repository.py").write_text(
        (ROOT / "service" / "repository.py").read_text(encoding="utf-8")
        + "\nfrom service.cli import common  # noqa: E402, F401\n", encoding="utf-8")
    (tmp_path / "solver" / "storage.py").write_text(
        "import sqlalchemy  # noqa: F401\n", encoding="utf-8")
    result = _lint_imports(tmp_path)
    report = result.stdout
    assert result.returncode != 0, report
    assert "service is not allowed to import worker" in report, report
    assert "service.shortcut -> worker.jobs" in report, report
    assert "service.repository -> service.cli.common" in report, report
    assert "solver.storage -> sqlalchemy" in report, report
    # a new service module must be placed in the layers, or the contract says so
    assert "service.shortcut" in report.split("are not listed as layers:")[1], report


def test_importing_the_command_line_loads_no_heavy_stack() -> None:
    code = ("import sys, service.cli.main\n"
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120, check=True)
    assert result.stdout.strip() == "", f"importing the CLI loads {result.stdout.strip()}"
