"""``hypodyn submit --from STUDY --set PATH=VALUE``: the RFC 6902 patch the CLI builds from the
parent's spec, and the argument errors it reports before calling any server."""

from __future__ import annotations

from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from service.cli.main import app
from service.cli.server import _set_patch

pytestmark = pytest.mark.unit

runner = CliRunner()
LIST: dict[str, Any] = {"space": {"kind": "list", "parameters": {
    "operating.pinion_torque": [150, 300], "damping.mesh_ratio": [0.03, 0.04]}}}
GRID: dict[str, Any] = {"space": {"kind": "grid", "parameters": {
    "operating.pinion_torque": [150, 300]}}}


def test_set_replaces_a_space_parameter_and_adds_a_new_one() -> None:
    assert _set_patch(["operating.pinion_torque=[50,150,300]", "backlash=1.2e-4"], GRID) == [
        {"op": "replace", "path": "/space/parameters/operating.pinion_torque",
         "value": [50, 150, 300]},
        {"op": "add", "path": "/space/parameters/backlash", "value": [1.2e-4]}]


def test_in_a_list_space_one_value_is_repeated_for_every_run() -> None:
    assert _set_patch(["backlash=1.2e-4"], LIST) == [
        {"op": "add", "path": "/space/parameters/backlash", "value": [1.2e-4, 1.2e-4]}]
    assert _set_patch(["damping.mesh_ratio=0.05"], LIST) == [
        {"op": "replace", "path": "/space/parameters/damping.mesh_ratio",
         "value": [0.05, 0.05]}]
    assert _set_patch([], LIST) == []


def test_a_slash_in_a_path_is_escaped_as_json_pointer() -> None:
    assert _set_patch(["a/b~c=1"], GRID)[0]["path"] == "/space/parameters/a~1b~0c"


@pytest.mark.parametrize(("option", "message"), [
    ("backlash", "--set 'backlash': give PATH=VALUE, e.g. --set backlash=1.2e-4"),
    ("backlash=abc", "--set backlash: 'abc' is neither a number nor a JSON list"),
    ("backlash=true", "--set backlash: 'true' is neither a number nor a JSON list"),
    ('backlash={"a": 1}', "--set backlash: '{\"a\": 1}' is neither a number nor a JSON list"),
])
def test_a_bad_set_option_names_itself(option: str, message: str,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(typer.Exit):
        _set_patch([option], GRID)
    assert message in capsys.readouterr().err


def test_submit_needs_a_study_file_or_from_and_set_needs_from() -> None:
    env = {"HYPODYN_SERVER": "http://127.0.0.1:9", "HYPODYN_TOKEN": "x" * 43}
    neither = runner.invoke(app, ["submit"], env=env)
    assert neither.exit_code == 2 and "give a study file or --from STUDY_ID" in neither.output
    stray = runner.invoke(app, ["submit", "study.json", "--set", "backlash=1"], env=env)
    assert stray.exit_code == 2 and "--set and --name go with --from STUDY_ID" in stray.output
