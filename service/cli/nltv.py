"""``hypodyn nltv``: nonlinear time-varying frequency sweeps."""

from __future__ import annotations

import json as jsonlib
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from service.cli.common import (
    err_console,
    fail,
    load_design,
    mesh_source,
    print_json,
    save_figure,
)
from solver.errors import SolverInputError
from solver.vocabulary import MeshModel, SweepDirection, SweepMode

if TYPE_CHECKING:
    import numpy as np

    from solver.nltv.history import ToothForceHistory
    from solver.nltv.outputs import PointSummary
    from solver.nltv.steady import SteadyState
    from solver.nltv.sweep import SweepResult
    from solver.nltv.system import NltvOptions, NltvSystem


def parse_sweep(text: str) -> np.ndarray:
    """``START:STOP:N`` (Hz) → N mesh frequencies, linearly spaced, ascending."""
    import numpy as np

    try:
        start_s, stop_s, n_s = text.split(":")
        start, stop, n = float(start_s), float(stop_s), int(n_s)
    except ValueError:
        fail(f"--sweep must be START:STOP:N in Hz (e.g. 100:5000:200), not {text!r}")
    if not 0 < start < stop or n < 1:
        fail(f"--sweep needs 0 < START < STOP and N ≥ 1, got {text!r}")
    return np.linspace(start, stop, n) if n > 1 else np.array([start])




def _interface_columns(system: NltvSystem, summary: PointSummary) -> dict[str, float]:
    out: dict[str, float] = {}
    for j, pair in enumerate(system.model.mesh.pairs):
        out[f"slot_{pair}_force_max"] = float(summary.interface_force_max[j])
        out[f"slot_{pair}_increment_rms"] = float(summary.interface_increment_rms[j])
        out[f"slot_{pair}_dynamic_factor"] = float(summary.interface_dynamic_factor[j])
    return out


def summary_rows(
    system: NltvSystem, result: SweepResult
) -> tuple[list[dict[str, Any]], dict[str, list[PointSummary]]]:
    from service.reports import scalar_row
    from solver.nltv.outputs import summarize

    rows, summaries = [], {}
    for direction, points in result.sweeps.items():
        summaries[direction] = [summarize(system, s) for s in points]
        for i, s in enumerate(summaries[direction]):
            rows.append(
                {
                    "direction": direction,
                    "point": i,
                    **scalar_row(s),
                    **_interface_columns(system, s),
                }
            )
    return rows, summaries


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


UNITS = {
    "mesh_frequency_hz": "Hz",
    "time": "s",
    "roll_angle": "rad",
    "dte": "m",
    "angular_dte": "rad",
    "net_force": "N",
    "force": "N",
    "quasi_static_force": "N",
    "dynamic_increment": "N",
}


def write_parquet(system: NltvSystem, result: SweepResult, path: Path) -> Path:
    """Time histories of every point (one row per recorded step) to ``path``, and each point's
    per-tooth force history to ``<stem>.tooth.parquet``; units in the schema metadata."""
    import numpy as np
    import pyarrow as pa  # type: ignore[import-untyped]
    import pyarrow.parquet as pq  # type: ignore[import-untyped]

    from solver.nltv.outputs import time_histories

    hist_tables, tooth_tables = [], []
    for direction, points in result.sweeps.items():
        for i, s in enumerate(points):
            h = time_histories(system, s)
            cols: dict[str, Any] = {
                "direction": pa.array([direction] * h.time.size),
                "point": np.full(h.time.size, i),
                "mesh_frequency_hz": np.full(h.time.size, s.mesh_frequency_hz),
                "time": h.time,
                "roll_angle": h.roll_angle,
                "dte": h.dte,
                "angular_dte": h.angular_dte,
                "net_force": h.net_force,
            }
            for j, pair in enumerate(system.model.mesh.pairs):
                cols[f"force_slot_{pair}"] = h.interface_force[:, j]
            hist_tables.append(pa.table(cols))
            tooth = _tooth(system, s)
            if tooth is not None:
                tooth_tables.append(
                    pa.table(
                        {
                            "direction": pa.array([direction] * tooth.time.size),
                            "point": np.full(tooth.time.size, i),
                            "mesh_frequency_hz": np.full(tooth.time.size, s.mesh_frequency_hz),
                            "pair": np.full(tooth.time.size, tooth.pair),
                            "time": tooth.time,
                            "roll_angle": tooth.roll_angle,
                            "force": tooth.force,
                            "quasi_static_force": tooth.quasi_static_force,
                            "dynamic_increment": tooth.dynamic_increment,
                        }
                    )
                )
    meta = {b"units": jsonlib.dumps(UNITS).encode(), b"coast_model": system.coast_model.encode()}
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.concat_tables(hist_tables)
    pq.write_table(table.replace_schema_metadata(meta), path, compression="zstd")
    tooth_path = path.with_suffix(".tooth.parquet")
    if tooth_tables:
        tooth = pa.concat_tables(tooth_tables)
        pq.write_table(tooth.replace_schema_metadata(meta), tooth_path, compression="zstd")
    return tooth_path


def _tooth(system: NltvSystem, steady: SteadyState) -> ToothForceHistory | None:
    from solver.nltv.history import tooth_force_history

    if system.kind != "multi":
        return None
    try:
        return tooth_force_history(system, steady)
    except SolverInputError:
        return None


def _run_sweep(
    system: NltvSystem,
    freqs: np.ndarray,
    mode: SweepMode,
    direction: SweepDirection,
    options: NltvOptions,
    workers: int | None,
) -> SweepResult:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from solver.nltv.sweep import sweep

    total = freqs.size * (2 if mode == "continuation" and direction == "both" else 1)
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    ) as bar:
        task = bar.add_task("NLTV sweep", total=total)
        return sweep(
            system,
            freqs,
            mode=mode,
            direction=direction,
            options=options,
            workers=workers,
            progress=lambda done, n: bar.update(task, completed=done),
        )


def nltv(
    design_file: Annotated[Path, typer.Argument(help="design JSON file")],
    ltca: Annotated[Path | None, typer.Option("--ltca", help="LTCA file, neutral format")] = None,
    synthetic: Annotated[bool, typer.Option("--synthetic", help="use the built-in LTCA")] = False,
    model: Annotated[MeshModel, typer.Option("--model", help="single- or multi-point")] = (
        "multi"
    ),
    sweep_spec: Annotated[str, typer.Option("--sweep", help="START:STOP:N mesh frequency, Hz")] = (
        "100:5000:200"
    ),
    mode: Annotated[SweepMode, typer.Option(
        "--mode", help="every point from the static state, or each from its neighbour")] = (
        "independent"
    ),
    direction: Annotated[SweepDirection, typer.Option(
        "--direction", help="continuation: sweep up, down or both ways")] = "both",
    torque: Annotated[float | None, typer.Option("--torque", help="pinion torque, N·m")] = None,
    record_cycles: Annotated[int, typer.Option("--record-cycles", help="recorded cycles")] = 32,
    workers: Annotated[int | None, typer.Option("--workers", help="threads")] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="summary table (.csv) or arrays (.parquet, plus a .csv summary)"
        ),
    ] = None,
    json: Annotated[bool, typer.Option("--json", help="print a JSON summary")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="sweep plot (PNG)")] = None,
    history_at: Annotated[
        str | None,
        typer.Option(
            "--history-at", help="comma-separated mesh frequencies (Hz) for time-history plots"
        ),
    ] = None,
    history_plot: Annotated[
        Path | None,
        typer.Option("--history-plot", help="time-history plot (PNG) at --history-at frequencies"),
    ] = None,
) -> None:
    """Steady-state NLTV response over a mesh-frequency sweep, with per-tooth forces.

    Without --ltca or --synthetic, the design's constant mesh with its TE amplitude is used.
    """
    import numpy as np

    from solver.mesh_source import nltv_system
    from solver.nltv.system import NltvOptions

    if out is not None and out.suffix.lower() not in (".csv", ".parquet"):
        fail(f"--out must end in .csv or .parquet, not {out.suffix!r}")
    design = load_design(design_file)
    src = mesh_source(design, ltca, synthetic, model, torque)
    freqs = parse_sweep(sweep_spec)
    try:
        options = NltvOptions(record_cycles=record_cycles)
        system = nltv_system(design, src)
    except SolverInputError as exc:
        fail(str(exc))
    result = _run_sweep(system, freqs, mode, direction, options, workers)
    rows, summaries = summary_rows(system, result)
    if out is not None:
        if out.suffix.lower() == ".parquet":
            tooth = write_parquet(system, result, out)
            write_csv(rows, out.with_suffix(".csv"))
            err_console.print(f"wrote {out}, {tooth} and {out.with_suffix('.csv')}")
        else:
            write_csv(rows, out)
    statuses = [r["status"] for r in rows]
    report = {
        "source": src.label,
        "mode": mode,
        "points": int(freqs.size),
        "statuses": {s: statuses.count(s) for s in sorted(set(statuses))},
        "jumps": [vars(j) for j in result.jumps],
        "hysteresis_hz": [list(b) for b in result.hysteresis_hz],
        "max_dte_rms_m": max(r["dte_rms"] for r in rows),
        "max_dynamic_factor": max(r["dynamic_factor"] for r in rows),
        "coast_model": system.coast_model,
    }
    if json:
        print_json(report)
    else:
        err_console.print_json(data=report)
        if out is None:
            typer.echo(jsonlib.dumps(rows[:3], indent=1)[:2000])
    if plot is not None:
        from service.plots import nltv_sweep_figure

        save_figure(nltv_sweep_figure(
            result.mesh_frequencies_hz, summaries, result,
            title=f"NLTV sweep: design '{design.name}'",
            subtitle=f"{src.label}, {src.torque:g} N·m pinion torque, {result.mode}"), plot)
    if history_plot is not None:
        from service.plots import nltv_history_figure

        targets = [float(x) for x in (history_at or f"{freqs[0]},{freqs[-1]}").split(",")]
        first = next(iter(result.sweeps.values()))
        chosen = [first[int(np.argmin(np.abs(freqs - t)))] for t in targets]
        save_figure(nltv_history_figure(
            system, chosen, title=f"NLTV time histories: design '{design.name}'",
            subtitle=f"{src.label}, {src.torque:g} N·m pinion torque"), history_plot)
