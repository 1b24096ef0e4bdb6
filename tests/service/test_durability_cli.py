"""``hypodyn durability`` on the per-tooth histories ``hypodyn nltv`` writes (typer CliRunner)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from service.cli.main import app
from solver.reference import reference_design_dict

pytestmark = pytest.mark.unit

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(design file, per-tooth Parquet) of a 3-point synthetic NLTV sweep."""
    tmp = tmp_path_factory.mktemp("durability")
    design = tmp / "design.json"
    design.write_text(json.dumps(reference_design_dict()), encoding="utf-8")
    out = tmp / "res.parquet"
    args = ["nltv", str(design), "--synthetic", "--sweep", "500:3000:3", "--record-cycles", "8"]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert (tmp / "res.tooth.parquet").is_file()
    return design, tmp / "res.tooth.parquet"


def _durability(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, ["durability", *args])
    return result.exit_code, result.stdout, result.stderr


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_durability_writes_a_consistent_table_and_plot(run: tuple[Path, Path]) -> None:
    design, tooth = run
    table, plot = tooth.parent / "damage.csv", tooth.parent / "d.png"
    code, out, err = _durability(
        str(tooth), "--design", str(design), "--json", "--out", str(table), "--plot", str(plot)
    )
    assert code == 0, err
    assert table.is_file() and plot.stat().st_size > 0
    report = json.loads(out)
    rows = _rows(table)
    assert len(rows) == 2 * 2 * (11 + 41)  # member × flank × mode × tooth
    drive = [r for r in rows if r["flank"] == "drive"]
    block = float(drive[0]["block_duration_s"])
    assert block == 3600.0
    for r in drive:
        d = float(r["damage_per_block"])
        assert math.isfinite(d) and d > 0.0
        assert float(r["life_blocks"]) == pytest.approx(1.0 / d, rel=1e-12)
        assert float(r["life_h"]) == pytest.approx(block / d / 3600.0, rel=1e-12)
        assert float(r["safety_factor"]) > 1.0  # 300 N·m is far below the knees
        assert float(r["cycles_per_block"]) >= float(r["passes_per_block"]) > 0.0
    pinion = next(r for r in drive if r["member"] == "pinion")
    gear = next(r for r in drive if r["member"] == "gear")
    assert float(gear["passes_per_block"]) == pytest.approx(
        float(pinion["passes_per_block"]) * 11 / 41, rel=1e-12
    )
    # provenance columns and the JSON summary
    assert pinion["solver_version"] and pinion["force_history_file"] == str(tooth)
    assert pinion["points"].count("res.tooth.parquet#") == 3
    assert "residue=half" in pinion["counting"]
    assert report["block_duration_s"] == 3600.0 and len(report["duty"]) == 3
    worst = {(w["member"], w["flank"], w["mode"]): w for w in report["worst"]}
    assert worst[("pinion", "drive", "contact")]["damage_per_block"] == pytest.approx(
        max(
            float(r["damage_per_block"])
            for r in drive
            if r["member"] == "pinion" and r["mode"] == "contact"
        ),
        rel=1e-12,
    )
    assert report["equivalent_torque"]["bending"]["torque"] == pytest.approx(300.0, rel=1e-12)
    kv = report["dynamic_factor"]
    assert len(kv["pinion_torque"]) == 1 and len(kv["pinion_speed_rpm"]) == 3
    assert all(0.5 < x < 2.0 for x in kv["kv"][0])


def test_durability_parquet_metadata_duty_and_kv_plot(run: tuple[Path, Path]) -> None:
    import pyarrow.parquet as pq

    design, tooth = run
    duty = tooth.parent / "duty.json"
    duty.write_text(
        json.dumps(
            {
                "block_duration_s": 7200,
                "points": [
                    {"point": 0, "time_share": 3},
                    {"point": 2, "time_share": 1, "pinion_torque": 600},
                ],
            }
        ),
        encoding="utf-8",
    )
    out, kv_plot = tooth.parent / "damage.parquet", tooth.parent / "kv.png"
    code, stdout, err = _durability(
        str(tooth),
        "--design",
        str(design),
        "--duty",
        str(duty),
        "--out",
        str(out),
        "--kv-plot",
        str(kv_plot),
        "--wear-coefficient",
        "1e-17",
        "--json",
    )
    assert code == 0, err
    assert kv_plot.stat().st_size > 0
    table = pq.read_table(out)
    meta = {k.decode(): json.loads(v) for k, v in table.schema.metadata.items()}
    assert meta["units"]["life_h"] == "h" and meta["material"]["critical_damage"] == 1.0
    assert meta["provenance"]["points"].endswith("#independent/2")
    report = json.loads(stdout)
    assert [p["duration_s"] for p in report["duty"]] == [5400.0, 1800.0]
    t_eq = report["equivalent_torque"]["bending"]
    assert 300.0 < t_eq["torque"] < 600.0
    wear = np.asarray(table.column("wear_depth_per_block_m"))
    flank = np.asarray(table.column("flank"))
    assert np.all(wear[flank == "drive"] > 0.0) and np.all(wear[flank == "coast"] == 0.0)


def test_durability_names_a_bad_material_field(run: tuple[Path, Path]) -> None:
    design, tooth = run
    material = tooth.parent / "material.json"
    material.write_text(json.dumps({"bending": {"knee_stres": 9e8}}), encoding="utf-8")
    code, _, err = _durability(str(tooth), "--design", str(design), "--material", str(material))
    assert code == 2 and "material.bending.knee_stres" in err


def test_durability_names_a_negative_time_share(run: tuple[Path, Path]) -> None:
    design, tooth = run
    duty = tooth.parent / "bad-duty.json"
    duty.write_text(json.dumps({"points": [{"point": 1, "time_share": -1}]}), encoding="utf-8")
    code, _, err = _durability(str(tooth), "--design", str(design), "--duty", str(duty))
    assert code == 2 and "duty.points[0].time_share" in err


def test_durability_without_a_summary_assumes_speed_and_torque(run: tuple[Path, Path]) -> None:
    import shutil

    design, tooth = run
    alone = tooth.parent / "alone"
    alone.mkdir(exist_ok=True)
    copy = alone / "res.tooth.parquet"
    shutil.copy(tooth, copy)
    code, out, err = _durability(str(copy), "--design", str(design), "--json", "--torque", "300")
    assert code == 0, err
    report = json.loads(out)
    assert report["notes"] and "no summary" in report["notes"][0]
    speeds = [p["pinion_speed_rpm"] for p in report["duty"]]
    np.testing.assert_allclose(speeds, np.array([500.0, 1750.0, 3000.0]) * 60 / 11, rtol=1e-12)
    assert not any(report["dynamic_factor"]["contact_loss"][0])
