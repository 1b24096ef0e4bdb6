"""The command line as a newcomer meets it, without a server: study files whose paths resolve
from the study file's folder (one ``error:`` line for a missing or malformed one), the data
folder admin commands refuse to invent, closed sets of choices listed by ``--help``,
``--version``, and tables that a pipe never wraps."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from service.cli.common import load_study_file
from service.cli.main import app
from tests.kit import ROOT

pytestmark = pytest.mark.unit

runner = CliRunner()
EXAMPLES = ROOT / "docs" / "examples"
REFERENCE = json.loads((ROOT / "solver" / "data" / "reference-design.json").read_text())
#: A server nothing listens on: every command below must fail before it is contacted.
NOWHERE = ["--server", "http://127.0.0.1:9", "--token", "t"]


@pytest.mark.parametrize("name", ["study.json", "durability-study.json"])
def test_example_study_files_resolve_their_design_from_their_own_folder(
        name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # not the repository root, not docs/examples
    doc = load_study_file(EXAMPLES / name)
    assert doc.design == REFERENCE
    assert doc.design_id is None and doc.ltca is None
    assert doc.spec["analysis"]["kind"] == "nltv" and doc.spec["mesh"]["kind"] == "builtin"


def _error(args: list[str]) -> str:
    """The one-line error of a refused command (exit 2, no traceback); its text."""
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    return lines[0]


def _study(folder: Path, design: object, **extra: object) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "study.json"
    spec = json.loads((EXAMPLES / "study.json").read_text())["spec"]
    path.write_text(json.dumps({"design": design, "spec": spec, **extra}), encoding="utf-8")
    return path


@pytest.mark.parametrize("command", [["submit"], ["study", "run"]])
def test_a_missing_design_file_is_one_line_naming_where_it_was_looked_for(
        command: list[str], tmp_path: Path) -> None:
    study = _study(tmp_path / "studies", "designs/gear.json")
    args = [*command, str(study), *(NOWHERE if command == ["submit"] else [])]
    line = _error(args)
    expected = (tmp_path / "studies" / "designs" / "gear.json").resolve()
    assert line == (f"error: {study}: design 'designs/gear.json' does not exist (looked for "
                    f"{expected}; paths in a study file are relative to the study file's "
                    "folder)")


@pytest.mark.parametrize("command", [["submit"], ["study", "run"]])
def test_a_malformed_design_file_is_one_line(command: list[str], tmp_path: Path) -> None:
    (tmp_path / "gear.json").write_text('{"teeth": ', encoding="utf-8")
    study = _study(tmp_path, "gear.json")
    args = [*command, str(study), *(NOWHERE if command == ["submit"] else [])]
    assert _error(args) == (f"error: {study}: design {tmp_path / 'gear.json'}: not valid "
                            "JSON: Expecting value at line 1, column 11")


def test_a_missing_ltca_file_and_a_folder_for_a_design_are_refused(tmp_path: Path) -> None:
    (tmp_path / "gear.json").write_text(json.dumps(REFERENCE), encoding="utf-8")
    study = _study(tmp_path, "gear.json", ltca="ltca.csv")
    assert _error(["submit", str(study), *NOWHERE]).startswith(
        f"error: {study}: ltca 'ltca.csv' does not exist (looked for ")
    (tmp_path / "sub").mkdir()
    study = _study(tmp_path, "sub")
    assert _error(["submit", str(study), *NOWHERE]).startswith(
        f"error: {study}: design 'sub' is not a file (looked for ")
    study.write_text("[1, 2]", encoding="utf-8")
    assert _error(["submit", str(study), *NOWHERE]) == (
        f"error: {study}: a study file must be a JSON object, not list")


def test_study_run_refuses_what_only_a_server_has(tmp_path: Path) -> None:
    study = tmp_path / "s.json"
    study.write_text(json.dumps({"design_id": "abc", "spec": {}}), encoding="utf-8")
    assert "'design_id' names a design stored on a server" in _error(["study", "run", str(study)])
    design = _study(tmp_path / "d", REFERENCE)
    assert _error(["study", "run", str(design), "--design", str(design)]) == (
        f"error: {design} names its design; give --design only with a bare study spec")


def test_submit_refuses_a_bare_spec_without_a_design(tmp_path: Path) -> None:
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(json.loads((EXAMPLES / "study.json").read_text())["spec"]))
    assert _error(["submit", str(bare), *NOWHERE]).startswith(
        f"error: {bare}: a bare study spec has no design")


@pytest.mark.parametrize("command", [["serve"], ["admin", "list-tokens"],
                                     ["admin", "create-token", "team"],
                                     ["admin", "prune", "--older-than", "1"]])
def test_admin_commands_refuse_to_start_a_data_folder_silently(
        command: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("HYPODYN_DATABASE_URL", raising=False)
    monkeypatch.delenv("HYPODYN_DATA_DIR", raising=False)
    line = _error(command)
    assert line.startswith(f"error: no hypodyn data folder at {tmp_path / 'hypodyn-data'} "
                           "(set HYPODYN_DATA_DIR to the folder")
    assert list(tmp_path.iterdir()) == []  # nothing was created
    elsewhere = tmp_path / "elsewhere"
    monkeypatch.setenv("HYPODYN_DATA_DIR", str(elsewhere))
    assert _error(command).startswith(f"error: no hypodyn data folder at {elsewhere} ")
    assert not elsewhere.exists()


@pytest.mark.parametrize(("command", "listed"), [
    (["nltv"], ["<independent|continuation>", "<up|down|both>", "<single|multi>"]),
    (["durability"], ["<half|periodic>", "<original|elementary|haibach>"]),
    (["serve"], ["<critical|error|warning|info|debug|trace>"]),
    (["studies", "kpis"], ["<asc|desc>"]),
])
def test_closed_sets_of_choices_are_listed_by_help(command: list[str], listed: list[str]
                                                   ) -> None:
    result = CliRunner(env={"COLUMNS": "200"}).invoke(app, [*command, "--help"])
    assert result.exit_code == 0
    for choices in listed:  # typer writes <a|b> (0.20 on) or [a|b] (0.19)
        bare = re.escape(choices[1:-1])
        assert re.search(rf"[<\[]{bare}[>\]]", result.stdout), result.stdout


def test_a_choice_outside_its_set_is_refused_naming_the_set(tmp_path: Path) -> None:
    result = runner.invoke(app, ["nltv", str(tmp_path / "d.json"), "--mode", "sideways"])
    assert result.exit_code == 2
    text = " ".join(result.output.replace("│", " ").split())  # typer's boxed error, unboxed
    assert "Invalid value for '--mode'" in text
    assert "'sideways' is not one of 'independent', 'continuation'." in text


def test_version_prints_the_installed_version() -> None:
    from importlib.metadata import version

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout == f"hypodyn {version('hypodyn')}\n"


def test_a_piped_table_is_never_wrapped() -> None:
    """rich wraps at 80 columns (or COLUMNS) when stdout is no terminal; hypodyn's console
    does not."""
    code = ("from rich.table import Table\n"
            "from service.cli.common import console\n"
            "t = Table(title='runs')\n"
            "for c in range(12): t.add_column(f'column {c}')\n"
            "t.add_row(*['succeeded'] * 12)\n"
            "console.print(t)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, check=True,
                          env={"PATH": "/usr/bin:/bin", "TERM": "xterm", "COLUMNS": "80"})
    (row,) = [line for line in done.stdout.splitlines() if "succeeded" in line]
    assert row.count("succeeded") == 12
    assert "succeede " not in done.stdout and "column 11" in done.stdout
