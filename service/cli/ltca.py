"""``hypodyn ltca``: generate LTCA data with the built-in LTCA, and check LTCA files."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from service.cli.common import console, fail, load_design, print_json, read_text
from solver.errors import LtcaFormatError, SolverInputError

if TYPE_CHECKING:
    from solver.ltca.data import LtcaData

ltca_app = typer.Typer(
    help="LTCA data: generate with the built-in LTCA, check files.", no_args_is_help=True
)




def _print_summary(data: LtcaData, title: str) -> None:
    from rich.table import Table

    from service.reports import ltca_load_cases

    table = Table(title=title)
    for col in (
        "torque (N·m)",
        "rolls",
        "cells",
        "pairs",
        "pairs in contact",
        "TE mean (µrad)",
        "TE p-p (µrad)",
    ):
        table.add_column(col, justify="right")
    for r in ltca_load_cases(data):
        table.add_row(
            f"{r['pinion_torque']:g}",
            str(r["roll_angles"]),
            str(r["cells"]),
            str(r["pairs"]),
            f"{r['mean_pairs_in_contact']:.2f}",
            f"{r['te_loaded_mean'] * 1e6:.2f}",
            f"{r['te_loaded_peak_to_peak'] * 1e6:.3f}",
        )
    console.print(table)


@ltca_app.command("synth")
def synth(
    design_file: Annotated[Path, typer.Argument(help="design JSON file")],
    torque: Annotated[
        list[float] | None,
        typer.Option("--torque", help="pinion torque, N·m (repeat for several load cases)"),
    ] = None,
    n_roll: Annotated[int, typer.Option("--n-roll", help="roll angles per mesh cycle")] = 24,
    out: Annotated[
        Path | None, typer.Option("--out", help="write the data here (.csv or .json)")
    ] = None,
    json: Annotated[bool, typer.Option("--json", help="print a JSON summary")] = False,
) -> None:
    """Generate LTCA data from the design's blank geometry and ease-off."""
    from service.reports import ltca_load_cases
    from solver.ltca.builtin import generate_ltca
    from solver.ltca.format import dumps_csv, dumps_json

    design = load_design(design_file)
    torques = torque or [design.operating.pinion_torque]
    if out is not None and out.suffix.lower() not in (".csv", ".json"):
        fail(f"--out must end in .csv or .json, not {out.suffix!r}")
    try:
        data = generate_ltca(design, torques, n_roll=n_roll)
    except SolverInputError as exc:
        fail(str(exc))
    if out is not None:
        text = dumps_json(data) if out.suffix.lower() == ".json" else dumps_csv(data)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")
    if json:
        print_json({"out": str(out) if out else None, "load_cases": ltca_load_cases(data)})
    else:
        _print_summary(data, f"Built-in LTCA, {design.name}")
        if out is not None:
            console.print(f"wrote {out}", highlight=False)


@ltca_app.command("check")
def check(
    file: Annotated[Path, typer.Argument(help="LTCA file in the neutral format (CSV or JSON)")],
    design_file: Annotated[
        Path | None,
        typer.Option(
            "--design", help="also check against this design (teeth, frames, orientation)"
        ),
    ] = None,
    json: Annotated[bool, typer.Option("--json", help="print a JSON report")] = False,
) -> None:
    """Validate an LTCA file; exit 1 listing every problem with its row and column."""
    from service.reports import ltca_load_cases
    from solver.ltca.format import loads

    design = load_design(design_file) if design_file is not None else None
    text = read_text(file, "LTCA file")
    try:
        data = loads(text, design)
    except LtcaFormatError as exc:
        if json:
            print_json(
                {
                    "valid": False,
                    "problems": [
                        {"location": p.location, "message": p.message} for p in exc.problems
                    ],
                }
            )
        else:
            console.print(f"[red]{file}: {len(exc.problems)} problems[/]")
            for p in exc.problems:
                console.print(f"  {p}", highlight=False)
        raise typer.Exit(1) from None
    except SolverInputError as exc:
        fail(f"{file}: {exc}", code=1)
    if json:
        print_json({"valid": True, "load_cases": ltca_load_cases(data)})
    else:
        _print_summary(data, f"{file}: valid")
