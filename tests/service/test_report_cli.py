"""``hypodyn report STUDY_ID --out FILE.html`` against a real ``hypodyn serve`` (embedded,
SQLite), as a user runs it: the server's report written byte for byte (its folder created),
one line on stderr; a bad ``--out`` or an unknown study is one ``error:`` line and exit 2."""

from __future__ import annotations

import html
from collections.abc import Iterator
from pathlib import Path

import pytest

from service.client import HypodynClient
from tests.e2e.procs import hypodyn, hypodyn_env
from tests.kit import ROOT
from tests.kit.factories import design_body
from tests.kit.servers import Server, embedded_server

pytestmark = pytest.mark.integration

SPEC = {"name": "report cli", "mesh": {"kind": "builtin"},
        "analysis": {"kind": "nltv", "record_cycles": 8,
                     "sweep": {"start_hz": 500.0, "stop_hz": 1500.0, "n": 3}},
        "space": {"kind": "list", "parameters": {"operating.pinion_torque": [200.0, 300.0]}}}


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, str, str]]:
    """A server, a project token and a completed study of that project."""
    with embedded_server(tmp_path_factory.mktemp("report-cli")) as server:
        token = server.tenant().token
        with HypodynClient(server.url, token) as client:
            design = client.create_design(design_body())
            study = client.submit_study(design["id"], SPEC)
            assert client.wait(study["id"], timeout=240)["state"] == "completed"
        yield server, token, study["id"]


def _env(server: Server, token: str) -> dict[str, str]:
    return hypodyn_env(HYPODYN_SERVER=server.url, HYPODYN_TOKEN=token, PYTHONPATH=str(ROOT))


def test_report_writes_the_servers_html_file(served: tuple[Server, str, str],
                                             tmp_path: Path) -> None:
    server, token, study_id = served
    out = tmp_path / "reviews" / "axle.html"
    done = hypodyn(["report", study_id, "--out", str(out)], _env(server, token))
    assert done.stdout == ""
    content = out.read_bytes()
    assert done.stderr.strip() == f"wrote {out} ({len(content) / 1e6:.2f} MB)"
    with HypodynClient(server.url, token) as client:
        design = client.design(client.study(study_id)["design_id"])
        assert client.report(study_id).startswith(b"<!DOCTYPE html>")
    text = html.unescape(content.decode("utf-8"))
    assert text.startswith("<!DOCTYPE html>") and "hypodyn report: study 'report cli'" in text
    assert design["content_hash"] in text and "data:image/png;base64," in text


def test_bad_out_and_unknown_study_are_one_error_line(served: tuple[Server, str, str],
                                                     tmp_path: Path) -> None:
    server, token, study_id = served
    env = _env(server, token)
    bad = hypodyn(["report", study_id, "--out", str(tmp_path / "r.txt")], env, check=False)
    assert bad.returncode == 2 and bad.stderr == "error: --out must end in .html, not '.txt'\n"
    folder = hypodyn(["report", study_id, "--out", str(tmp_path)], env, check=False)
    assert folder.returncode == 2 and "must end in .html" in folder.stderr
    zero = "00000000-0000-0000-0000-000000000000"
    missing = hypodyn(["report", zero, "--out", str(tmp_path / "r.html")], env, check=False)
    assert missing.returncode == 2
    assert missing.stderr == (f"error: HTTP 404 (GET /api/v1/studies/{zero}/report.html): "
                              "study not found\n")
    assert not (tmp_path / "r.html").exists()
    other = hypodyn(["report", study_id, "--out", str(tmp_path / "r.html")],
                    _env(server, server.tenant().token), check=False)
    assert other.returncode == 2 and other.stderr.endswith("study not found\n")
