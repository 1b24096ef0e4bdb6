"""The ``hypodyn`` command line.

Scriptable: every command takes ``--json`` for machine-readable output on stdout, writes
plots as PNG with ``--plot FILE``, and exits 2 on bad input with a message naming the field.
"""

# Start-up: this module and the command modules it registers import only typer, rich's
# console and the vocabulary; each command imports the numerical and service stacks it needs
# in its body, so `hypodyn --help` and `hypodyn --version` return at once
# (tests/test_architecture.py checks which stacks importing this module loads).

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from service.cli import analytics as analytics_cli
from service.cli import report as report_cli
from service.cli import server as server_cli
from service.cli import studies as studies_cli
from service.cli import worker as worker_cli
from service.cli.common import (
    console,
    fail,
    load_design,
    mesh_source,
    print_json,
    save_figure,
)
from service.cli.demo import run_demo
from service.cli.durability import durability
from service.cli.ltca import ltca_app
from service.cli.nltv import nltv
from solver.vocabulary import MeshModel, StiffnessDefinition, UnloadedTe

app = typer.Typer(help=__doc__, no_args_is_help=True, add_completion=False)


def _version(show: bool) -> None:
    if show:
        from importlib.metadata import PackageNotFoundError, version

        try:
            typer.echo(f"hypodyn {version('hypodyn')}")
        except PackageNotFoundError:
            typer.echo("hypodyn (not installed)")
        raise typer.Exit()


@app.callback()
def _options(
    show_version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="print the version and exit")] = False,
) -> None:
    """Multi-point mesh synthesis and nonlinear dynamics of hypoid gear pairs."""

app.add_typer(ltca_app, name="ltca")
app.command("nltv")(nltv)
app.command("durability")(durability)
app.command("report")(report_cli.report)
server_cli.register(app)    # serve, admin, submit, status, results, durability-remote
studies_cli.register(app)   # studies list|show|cancel|resubmit|plot, runs show
worker_cli.register(app)    # worker, study run
analytics_cli.register(app)  # sensitivity, export --optuna

DesignArg = Annotated[Path, typer.Argument(help="design JSON file (SI units)")]
LtcaOpt = Annotated[Path | None, typer.Option("--ltca", help="LTCA file, neutral format")]
SyntheticOpt = Annotated[bool, typer.Option("--synthetic", help="use the built-in LTCA")]
ModelOpt = Annotated[MeshModel, typer.Option("--model", help="single- or multi-point mesh")]
TorqueOpt = Annotated[float | None, typer.Option("--torque", help="pinion torque, N·m")]
JsonOpt = Annotated[bool, typer.Option("--json", help="print JSON on stdout")]
PlotOpt = Annotated[Path | None, typer.Option("--plot", help="write a PNG plot here")]
UnloadedOpt = Annotated[UnloadedTe, typer.Option("--unloaded-te", help="per-pair or common e0")]
StiffOpt = Annotated[StiffnessDefinition, typer.Option("--stiffness", help="secant/incremental")]


@app.command()
def mesh(
    design_file: DesignArg,
    ltca: LtcaOpt = None,
    synthetic: SyntheticOpt = False,
    model: ModelOpt = "multi",
    torque: TorqueOpt = None,
    unloaded_te: UnloadedOpt = "per_pair",
    stiffness: StiffOpt = "secant",
    json: JsonOpt = False,
    plot: PlotOpt = None,
) -> None:
    """Synthesize mesh parameters; print the time-averaged parameters of each interface."""
    from rich.table import Table

    from service.reports import mesh_rows

    design = load_design(design_file)
    src = mesh_source(
        design, ltca, synthetic, model, torque, unloaded_te, stiffness, allow_constant=False
    )
    assert src.table is not None
    rows = mesh_rows(src.table)
    if json:
        print_json(
            {
                "source": src.label,
                "pinion_torque": src.table.pinion_torque,
                "contact_ratio": src.table.contact_ratio,
                "options": src.table.options,
                "interfaces": rows,
            }
        )
    else:
        table = Table(
            title=f"{src.label} at {src.table.pinion_torque:g} N·m "
            f"(loaded contact ratio {src.table.contact_ratio:.2f})"
        )
        for col in (
            "pair",
            "contact",
            "k̄ (N/m)",
            "F̄ (N)",
            "λ̄_pz (mm)",
            "λ̄_gz (mm)",
            "mesh point (mm)",
            "LOA",
            "max ρ",
        ):
            table.add_column(col, justify="right")
        for r in rows:
            table.add_row(
                str(r["pair"]),
                f"{r['contact_fraction']:.2f}",
                f"{r['stiffness']:.4g}",
                f"{r['force']:.5g}",
                f"{r['lambda_pz'] * 1e3:.3f}",
                f"{r['lambda_gz'] * 1e3:.3f}",
                " ".join(f"{x * 1e3:.2f}" for x in r["mesh_point"]),
                " ".join(f"{x:.3f}" for x in r["line_of_action"]),
                f"{r['max_dropped_couple']:.3g}",
            )
        console.print(table)
    if plot is not None:
        from service.plots import mesh_parameters_figure

        other: MeshModel = "single" if model == "multi" else "multi"
        src2 = mesh_source(
            design, ltca, synthetic, other, torque, unloaded_te, stiffness, allow_constant=False
        )
        assert src2.table is not None
        single, multi = (
            (src.table, src2.table) if model == "single" else (src2.table, src.table)
        )
        save_figure(mesh_parameters_figure(single, multi,
                                           title=f"Mesh parameters: design '{design.name}'"),
                    plot)


@app.command("modes")
def modes_command(
    design_file: DesignArg,
    ltca: LtcaOpt = None,
    synthetic: SyntheticOpt = False,
    model: ModelOpt = "multi",
    torque: TorqueOpt = None,
    json: JsonOpt = False,
    plot: PlotOpt = None,
) -> None:
    """Undamped natural frequencies and each mode's mesh strain-energy fraction.

    Without --ltca or --synthetic, the design's mesh_constant block is the mesh.
    """
    from rich.table import Table

    from service.reports import modes_payload
    from solver.linear import modes
    from solver.model import build_model

    design = load_design(design_file)
    src = mesh_source(design, ltca, synthetic, model, torque)
    result = modes(build_model(design, src.mean))
    payload = modes_payload(result, src.label)
    if json:
        print_json(payload)
    else:
        table = Table(title=f"Natural frequencies, {src.label}")
        for col in ("mode", "f (Hz)", "mesh energy", "dominant DOF"):
            table.add_column(col, justify="right")
        for i, (f, e, d) in enumerate(
            zip(
                payload["natural_frequencies_hz"],
                payload["mesh_energy_fraction"],
                payload["dominant_dof"],
                strict=True,
            )
        ):
            table.add_row(str(i), f"{f:.2f}", f"{e:.3f}", d)
        console.print(table)
    if plot is not None:
        from service.plots import modes_figure

        save_figure(modes_figure(result, title=f"Natural frequencies: design '{design.name}'",
                                 subtitle=f"{src.label}, {src.torque:g} N·m pinion torque"),
                    plot)


FminOpt = Annotated[float, typer.Option("--fmin", help="lowest mesh frequency, Hz")]
FmaxOpt = Annotated[float, typer.Option("--fmax", help="highest mesh frequency, Hz")]
NOpt = Annotated[int, typer.Option("--n", help="number of frequencies")]
OutOpt = Annotated[Path | None, typer.Option("--out", help="write the table here (CSV)")]


@app.command()
def lti(
    design_file: DesignArg,
    ltca: LtcaOpt = None,
    synthetic: SyntheticOpt = False,
    model: ModelOpt = "multi",
    torque: TorqueOpt = None,
    fmin: FminOpt = 100.0,
    fmax: FmaxOpt = 5000.0,
    n: NOpt = 491,
    out: OutOpt = None,
    json: JsonOpt = False,
    plot: PlotOpt = None,
) -> None:
    """Frequency response to TE excitation over a mesh-frequency range, as CSV.

    Columns: mesh frequency, angular and translational DTE, net mesh force, and each
    interface's dynamic force (amplitudes; SI units).
    """
    import numpy as np

    from service.reports import frequency_table_csv
    from solver.linear import frequency_response
    from solver.model import build_model

    if not 0 < fmin < fmax or n < 2:
        fail(f"need 0 < --fmin < --fmax and --n ≥ 2 (got {fmin}, {fmax}, {n})")
    design = load_design(design_file)
    src = mesh_source(design, ltca, synthetic, model, torque)
    fr = frequency_response(build_model(design, src.mean), np.linspace(fmin, fmax, n))
    csv_text = frequency_table_csv(fr, src.mean)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(csv_text, encoding="utf-8")
    if json:
        k = int(np.argmax(np.abs(fr.angular_dte)))
        print_json(
            {
                "source": src.label,
                "n_frequencies": n,
                "peak_angular_dte_hz": float(fr.mesh_frequencies_hz[k]),
                "peak_angular_dte_rad": float(np.abs(fr.angular_dte[k])),
                "peak_net_force_n": float(np.max(np.abs(fr.net_force_loa))),
                "csv": str(out) if out else None,
            }
        )
    elif out is None:
        typer.echo(csv_text, nl=False)
    if plot is not None:
        from service.plots import frequency_response_figure

        labels = [f"pair {p}" for p in src.mean.pairs]
        save_figure(frequency_response_figure(
            {src.label: fr}, labels, title=f"Frequency response (LTI): design '{design.name}'",
            subtitle=f"{src.label}, {src.torque:g} N·m pinion torque"), plot)


SpeedOpt = Annotated[float, typer.Option("--speed-max", help="highest pinion speed, rpm")]


@app.command("campbell")
def campbell_command(
    design_file: DesignArg,
    ltca: LtcaOpt = None,
    synthetic: SyntheticOpt = False,
    model: ModelOpt = "multi",
    torque: TorqueOpt = None,
    speed_max: SpeedOpt = 6000.0,
    n: NOpt = 31,
    json: JsonOpt = False,
    plot: PlotOpt = None,
) -> None:
    """Damped gyroscopic natural frequencies against pinion speed (Campbell data)."""
    import numpy as np
    from rich.table import Table

    from solver.linear import campbell
    from solver.model import build_model

    if speed_max <= 0 or n < 2:
        fail(f"need --speed-max > 0 and --n ≥ 2 (got {speed_max}, {n})")
    design = load_design(design_file)
    src = mesh_source(design, ltca, synthetic, model, torque)
    speeds = np.linspace(0.0, speed_max, n) * 2.0 * np.pi / 60.0
    result = campbell(build_model(design, src.mean), speeds)
    payload = {
        "source": src.label,
        "pinion_speed_rpm": (speeds * 60 / (2 * np.pi)).tolist(),
        "damped_frequencies_hz": result.damped_frequencies_hz.tolist(),
        "damping_ratios": result.damping_ratios.tolist(),
        "whirl": result.whirl.tolist(),
    }
    if json:
        print_json(payload)
    else:
        table = Table(title=f"Damped natural frequencies (Hz) at 0 and {speed_max:g} rpm")
        for col in ("mode", "0 rpm", f"{speed_max:g} rpm", "ζ", "whirl"):
            table.add_column(col, justify="right")
        for r in range(result.damped_frequencies_hz.shape[1]):
            w = {1: "forward", -1: "backward", 0: ""}[int(result.whirl[-1, r])]
            table.add_row(
                str(r),
                f"{result.damped_frequencies_hz[0, r]:.1f}",
                f"{result.damped_frequencies_hz[-1, r]:.1f}",
                f"{result.damping_ratios[0, r]:.4f}",
                w,
            )
        console.print(table)
    if plot is not None:
        from service.plots import campbell_figure

        save_figure(campbell_figure(result, design.teeth.pinion,
                                    title=f"Campbell diagram: design '{design.name}'",
                                    subtitle=src.label), plot)


DemoOut = Annotated[Path, typer.Option("--out", help="folder for the plots and tables")]


@app.command()
def demo(out: DemoOut = Path("out/demo"), json: JsonOpt = False) -> None:
    """Run the reference design end to end and write plots and tables to --out."""
    run_demo(out, as_json=json)


if __name__ == "__main__":  # pragma: no cover
    app()
