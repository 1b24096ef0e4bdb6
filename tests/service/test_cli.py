"""The command line, run in-process (typer's CliRunner) and once as the installed program."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from service.cli.main import app
from solver.ltca.format import loads
from solver.reference import reference_design, reference_design_dict

pytestmark = pytest.mark.unit

runner = CliRunner()


@pytest.fixture()
def design_file(tmp_path: Path) -> Path:
    path = tmp_path / "design.json"
    path.write_text(json.dumps(reference_design_dict()), encoding="utf-8")
    return path


def _invoke(*args: str) -> tuple[int, str]:
    """Exit code and stdout (progress and errors go to stderr: see ``_stderr``)."""
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout


def _stderr(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stderr


def test_modes_json_uses_the_constant_mesh(design_file: Path) -> None:
    code, out = _invoke("modes", str(design_file), "--json")
    assert code == 0, out
    payload = json.loads(out)
    f = payload["natural_frequencies_hz"]
    assert len(f) == 14 and f == sorted(f) and abs(f[0]) < 1e-6
    assert payload["source"].startswith("constant single-point")
    assert len(payload["mesh_energy_fraction"]) == 14
    # the constant single-point mesh: mesh energy fractions of all modes add up to 1
    assert sum(payload["mesh_energy_fraction"]) == pytest.approx(1.0, rel=1e-9)


def test_modes_with_the_builtin_ltca_differ_from_the_constant_mesh(design_file: Path) -> None:
    code, out = _invoke("modes", str(design_file), "--synthetic", "--model", "multi", "--json")
    assert code == 0, out
    multi = json.loads(out)["natural_frequencies_hz"]
    const = json.loads(_invoke("modes", str(design_file), "--json")[1])["natural_frequencies_hz"]
    assert not np.allclose(multi, const)


def test_ltca_synth_writes_a_file_that_check_accepts(design_file: Path, tmp_path: Path) -> None:
    out_file = tmp_path / "ltca.csv"
    code, out = _invoke(
        "ltca",
        "synth",
        str(design_file),
        "--torque",
        "50",
        "--torque",
        "300",
        "--out",
        str(out_file),
        "--json",
    )
    assert code == 0, out
    data = loads(out_file.read_text(encoding="utf-8"), reference_design())
    assert [lc.pinion_torque for lc in data.load_cases] == [50.0, 300.0]
    code, out = _invoke("ltca", "check", str(out_file), "--design", str(design_file), "--json")
    assert code == 0 and json.loads(out)["valid"] is True


def test_ltca_check_lists_problems_with_row_and_column(design_file: Path, tmp_path: Path) -> None:
    good = tmp_path / "ltca.csv"
    assert _invoke("ltca", "synth", str(design_file), "--out", str(good))[0] == 0
    lines = good.read_text(encoding="utf-8").splitlines()
    header_row = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    cols = lines[header_row].split(",")
    row = lines[header_row + 3].split(",")
    row[cols.index("force")] = "-5.0"
    lines[header_row + 3] = ",".join(row)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n", encoding="utf-8")
    code, out = _invoke("ltca", "check", str(bad), "--json")
    assert code == 1
    problems = json.loads(out)["problems"]
    assert any(p["location"] == f"row {header_row + 4}, column force" for p in problems), problems


def test_mesh_table_json_per_pair(design_file: Path, tmp_path: Path) -> None:
    plot = tmp_path / "mesh.png"
    code, out = _invoke("mesh", str(design_file), "--synthetic", "--json", "--plot", str(plot))
    assert code == 0, out
    payload = json.loads(out)
    assert payload["contact_ratio"] > 2.0
    forces = [row["force"] for row in payload["interfaces"]]
    assert len(forces) >= 3
    lam_pz = [row["lambda_pz"] for row in payload["interfaces"]]
    # the pairs carry the pinion torque: Σ F̄_j λ̄_pz,j ≈ T_p (means of products ≠ products of
    # means, so not exact)
    assert sum(f * lam for f, lam in zip(forces, lam_pz, strict=True)) == pytest.approx(
        300, rel=0.02
    )
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_lti_writes_csv_with_one_row_per_frequency(design_file: Path, tmp_path: Path) -> None:
    out_file = tmp_path / "lti.csv"
    code, out = _invoke(
        "lti",
        str(design_file),
        "--fmin",
        "100",
        "--fmax",
        "5000",
        "--n",
        "50",
        "--out",
        str(out_file),
        "--json",
    )
    assert code == 0, out
    lines = out_file.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("mesh_frequency_hz,angular_dte_rad,net_force_n")
    assert len(lines) == 51
    peak = json.loads(out)["peak_angular_dte_hz"]
    assert 100 <= peak <= 5000


def test_bad_design_names_the_field(tmp_path: Path) -> None:
    data = reference_design_dict()
    data["bodies"]["pinion"]["mass"] = -3.0  # type: ignore[index]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    code, err = _stderr("modes", str(path))
    assert code == 2
    assert "bodies.pinion.mass: Input should be greater than 0" in err


def test_missing_mesh_source_is_explained(tmp_path: Path) -> None:
    data = reference_design_dict()
    del data["mesh_constant"]
    path = tmp_path / "no-mesh.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    code, err = _stderr("modes", str(path))
    assert code == 2 and "give --ltca FILE or --synthetic" in err


def test_installed_demo_runs_end_to_end(tmp_path: Path) -> None:
    result = subprocess.run(
        ["hypodyn", "demo", "--out", str(tmp_path), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert summary["loaded_contact_ratio"]["300"] > summary["loaded_contact_ratio"]["50"]
    # the demo's parameter study ran through the embedded service path: 3 runs, all succeeded
    study = summary["study"]
    assert study["state"] == "completed"
    assert [r["state"] for r in study["runs"]] == ["succeeded"] * 3
    for name in (
        "mesh-parameters.png",
        "frequency-response.png",
        "modes.png",
        "campbell.png",
        "ltca-reference.csv",
        "lti-multi-point.csv",
    ):
        assert (tmp_path / name).stat().st_size > 1000, name


def test_nltv_sweep_writes_summary_arrays_and_plots(design_file: Path, tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    out = tmp_path / "nltv.parquet"
    code, stdout = _invoke(
        "nltv",
        str(design_file),
        "--synthetic",
        "--sweep",
        "500:4000:6",
        "--record-cycles",
        "8",
        "--out",
        str(out),
        "--json",
        "--plot",
        str(tmp_path / "sweep.png"),
        "--history-at",
        "1000",
        "--history-plot",
        str(tmp_path / "hist.png"),
    )
    assert code == 0, stdout
    report = json.loads(stdout)
    assert report["points"] == 6 and report["statuses"] == {"periodic": 6}
    assert report["coast_model"] == "mirrored drive-side parameters"
    summary = (tmp_path / "nltv.csv").read_text(encoding="utf-8").splitlines()
    assert len(summary) == 7 and "dte_rms" in summary[0].split(",")
    histories = pq.read_table(out)
    assert json.loads(histories.schema.metadata[b"units"])["net_force"] == "N"
    assert set(histories.column("point").to_pylist()) == set(range(6))
    tooth = pq.read_table(tmp_path / "nltv.tooth.parquet")
    force = np.asarray(tooth.column("force"))
    assert force.max() > 1e3 and force[0] < 0.2 * force.max()  # one engagement: rises from ~0
    for png in ("sweep.png", "hist.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"


def test_nltv_rejects_a_bad_sweep(design_file: Path) -> None:
    code, err = _stderr("nltv", str(design_file), "--sweep", "5000:100:3")
    assert code == 2 and "--sweep needs 0 < START < STOP" in err
