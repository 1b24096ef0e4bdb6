"""``hypodyn durability``: fatigue damage, life and safety factors from per-tooth forces.

Reads the per-tooth force histories ``hypodyn nltv --out X.parquet`` writes to
``X.tooth.parquet`` (and, when present, its summary ``X.csv`` for each point's torque, speed and
contact regime), builds the duty cycle, and writes one row per member × flank × mode × tooth
with units in the column names and provenance columns (docs/durability.md).
"""

from __future__ import annotations

import csv
import importlib.metadata
import json as jsonlib
import math
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from service.cli.common import err_console, fail, load_design, print_json, read_text, save_figure
from service.durability.defaults import DEFAULT_BLOCK_S, DEFAULT_REQUIRED_LIFE_H
from solver.errors import SolverInputError
from solver.vocabulary import MinerVariant, ResidueMode

if TYPE_CHECKING:
    import numpy as np

    from solver.design import Design
    from solver.durability import MaterialData, SimulatedPoint

TOOTH_COLUMNS = ("direction", "point", "mesh_frequency_hz", "pair", "time", "force")
QUASI_STATIC = "quasi_static_force"




def _read_json(path: Path, what: str) -> Any:
    try:
        return jsonlib.loads(read_text(path, what))
    except jsonlib.JSONDecodeError as exc:
        fail(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")


def _summary_rows(path: Path) -> dict[tuple[str, int], dict[str, str]]:
    """The NLTV summary CSV rows by (direction, point), or nothing if there is no such file."""
    if not path.is_file():
        return {}
    with path.open(newline="", encoding="utf-8") as fh:
        return {(r["direction"], int(r["point"])): r for r in csv.DictReader(fh)}


def summary_path(tooth_path: Path) -> Path:
    """``X.csv`` next to ``X.tooth.parquet``."""
    name = tooth_path.name
    stem = name[: -len(".tooth.parquet")] if name.endswith(".tooth.parquet") else tooth_path.stem
    return tooth_path.with_name(stem + ".csv")


def _read_tooth_table(path: Path) -> Any:
    """The per-tooth Parquet table, after checking it exists, has the columns and has rows."""
    import pyarrow.parquet as pq  # type: ignore[import-untyped]

    if not path.is_file():
        fail(f"cannot read per-tooth results {str(path)!r}: no such file")
    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as exc:
        fail(f"cannot read per-tooth results {str(path)!r}: {exc}")
    missing = [c for c in (*TOOTH_COLUMNS, QUASI_STATIC) if c not in table.column_names]
    if missing:
        fail(
            f"{path}: column {missing[0]!r} missing (write it with `hypodyn nltv --out X.parquet`)"
        )
    if table.num_rows == 0:
        fail(f"{path}: the per-tooth force history is empty (force: no samples)")
    return table


def load_points(
    path: Path, design: Design, torque: float | None
) -> tuple[list[SimulatedPoint], list[str]]:
    """Simulated points of a per-tooth Parquet file (with its summary CSV when present), and
    notes on what had to be assumed."""
    import numpy as np

    from solver.durability import SimulatedPoint

    table = _read_tooth_table(path)
    cols = {c: table.column(c).to_pylist() for c in ("direction", "point", "pair")}
    arrays = {
        c: np.asarray(table.column(c), dtype=np.float64)
        for c in ("mesh_frequency_hz", "time", "force", QUASI_STATIC)
    }
    summary = _summary_rows(summary_path(path))
    notes = [] if summary else [f"no summary {summary_path(path).name}: torque and regime assumed"]
    groups: dict[tuple[str, int], dict[int, list[int]]] = {}
    for i, key in enumerate(zip(cols["direction"], cols["point"], strict=True)):
        groups.setdefault(key, {}).setdefault(cols["pair"][i], []).append(i)
    points = []
    for (direction, point), by_pair in groups.items():
        label = f"{path.name}#{direction}/{point}"
        force, quasi = _histories(by_pair, arrays)
        row = summary.get((direction, point))
        if row is None:
            first = next(iter(by_pair.values()))[0]
            speed = 60.0 * float(arrays["mesh_frequency_hz"][first]) / design.teeth.pinion
            sim_torque = design.operating.pinion_torque if torque is None else torque
            points.append(SimulatedPoint(label, speed, sim_torque, force, quasi))
            continue
        period = int(row.get("period") or 0)
        if period > 1 and period != len(by_pair):
            notes.append(
                f"{label}: period {period} but {len(by_pair)} tooth histories; every tooth "
                "assumed to see the recorded ones"
            )
        points.append(
            SimulatedPoint(
                label=label,
                pinion_speed_rpm=float(row["pinion_speed_rpm"]),
                pinion_torque=float(row["pinion_torque"]),
                force=force,
                quasi_static_force=quasi,
                regime=row.get("regime"),
                separation_fraction=float(row.get("separation_fraction") or 0.0),
            )
        )
    return points, notes




def _histories(
    by_pair: dict[int, list[int]], arrays: dict[str, np.ndarray]
) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Force and quasi-static histories per pair, time-ordered, in pair-class order P mod m
    (m the number of pairs of the point)."""
    import numpy as np

    from solver.durability import pair_class_order

    force, quasi = [], []
    for pair in pair_class_order(by_pair):
        rows = np.asarray(by_pair[pair])
        rows = rows[np.argsort(arrays["time"][rows], kind="stable")]
        force.append(arrays["force"][rows])
        quasi.append(arrays[QUASI_STATIC][rows])
    return tuple(force), tuple(quasi)






def write_table(rows: list[dict[str, Any]], path: Path, metadata: dict[str, Any]) -> None:
    """CSV or Parquet (units and provenance in the schema metadata) by suffix."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(rows)
        meta = {k.encode(): jsonlib.dumps(v).encode() for k, v in metadata.items()}
        pq.write_table(table.replace_schema_metadata(meta), path, compression="zstd")
        return
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)




def _material(path: Path | None, miner: MinerVariant | None) -> MaterialData:
    from solver.durability import iso_case_carburized, material_from_mapping

    data = _read_json(path, "material file") if path is not None else {}
    if miner is not None:
        data = {**data, **{m: {**data.get(m, {}), "miner": miner} for m in ("bending", "contact")}}
    try:
        return material_from_mapping(data, iso_case_carburized())
    except SolverInputError as exc:
        fail(f"{path or '--miner'}: {exc}")


def durability(
    results: Annotated[Path, typer.Argument(help="per-tooth histories X.tooth.parquet")],
    design_file: Annotated[Path, typer.Option("--design", help="design JSON file")],
    duty_file: Annotated[Path | None, typer.Option("--duty", help="duty cycle JSON")] = None,
    material_file: Annotated[
        Path | None, typer.Option("--material", help="S-N material data JSON")
    ] = None,
    factors_file: Annotated[
        Path | None, typer.Option("--stress-factors", help="c_F, c_H per member/flank JSON")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="damage table (.csv or .parquet)")
    ] = None,
    plot: Annotated[Path | None, typer.Option("--plot", help="damage per tooth (PNG)")] = None,
    kv_plot: Annotated[Path | None, typer.Option("--kv-plot", help="K_v plot (PNG)")] = None,
    block_duration: Annotated[
        float, typer.Option("--block-duration", help="block duration for time shares, s")
    ] = DEFAULT_BLOCK_S,
    required_life_h: Annotated[
        float, typer.Option("--required-life-hours", help="life for the safety factors, h")
    ] = DEFAULT_REQUIRED_LIFE_H,
    torque: Annotated[
        float | None, typer.Option("--torque", help="simulated torque without a summary, N·m")
    ] = None,
    residue: Annotated[ResidueMode, typer.Option(
        "--residue", help="rainflow residue: half cycles (ASTM), or closed as if periodic")
    ] = "half",
    miner: Annotated[
        MinerVariant | None, typer.Option(
            "--miner", help="Miner rule below the knee, both modes (default: the material's)")
    ] = None,
    wear_coefficient: Annotated[
        float | None, typer.Option("--wear-coefficient", help="Archard k_d, m²/N")
    ] = None,
    json: Annotated[bool, typer.Option("--json", help="print a JSON summary")] = False,
) -> None:
    """Miner damage, life and safety factors per tooth and flank from `hypodyn nltv` results.

    Without --duty every simulated point gets an equal share of a --block-duration block at its
    simulated torque. Stresses use the simplified mean-point factors unless --stress-factors
    gives them; the simulated force already holds the dynamics, so K_v is not applied.
    """
    from service.durability.report import UNITS, damage_rows, study_report
    from service.export import hypodyn_version
    from service.plots import durability_damage_figure, dynamic_factor_map_figure
    from solver.durability import (
        default_duty,
        durability_study,
        duty_from_mapping,
        stress_factors_from_mapping,
    )

    if out is not None and out.suffix.lower() not in (".csv", ".parquet"):
        fail(f"--out must end in .csv or .parquet, not {out.suffix!r}")
    if not (math.isfinite(required_life_h) and required_life_h > 0):
        fail(f"--required-life-hours must be > 0, not {required_life_h!r}")
    design = load_design(design_file)
    points, notes = load_points(results, design, torque)
    material = _material(material_file, miner)
    try:
        factors = stress_factors_from_mapping(
            _read_json(factors_file, "stress factors") if factors_file else {}, design
        )
        duty = (
            duty_from_mapping(
                _read_json(duty_file, "duty cycle"), points, block_duration=block_duration
            )
            if duty_file is not None
            else default_duty(points, block_duration)
        )
        study = durability_study(
            design,
            points,
            duty,
            material=material,
            stress_factors=factors,
            required_life=required_life_h * 3600.0,
            residue=residue,
            wear_coefficient=wear_coefficient,
        )
    except SolverInputError as exc:
        fail(str(exc))
    provenance = {
        "force_history_file": str(results),
        "points": ";".join(p.label for p in duty.points),
        "solver_version": hypodyn_version(),
        "material": material.name,
        "counting": f"rainflow {importlib.metadata.version('rainflow')} ASTM E1049 3-point, "
        f"residue={residue}",
    }
    if out is not None:
        metadata = {
            "units": UNITS,
            "provenance": provenance,
            "material": asdict(material),
            "notes": notes,
        }
        write_table(damage_rows(study, provenance), out, metadata)
        err_console.print(f"wrote {out}", highlight=False)
    report = study_report(study, out, provenance, notes)
    if json:
        print_json(report)
    else:
        err_console.print_json(data=report)
    if plot is not None:
        figure = durability_damage_figure(study.damage, block_duration_s=study.duty.duration,
                                          material=study.material.name,
                                          title=f"Durability: design '{design.name}'")
        save_figure(figure, plot)
    if kv_plot is not None:
        save_figure(dynamic_factor_map_figure(
            study.dynamic_factor, title=f"K_v map: design '{design.name}'"), kv_plot)
