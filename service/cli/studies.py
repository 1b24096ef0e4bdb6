"""``hypodyn studies list|show|cancel|resubmit|plot|kpis`` and ``hypodyn runs show``: the study and
run operations of the API from the command line (``--server``/``--token`` or
``HYPODYN_SERVER``/``HYPODYN_TOKEN``, as ``hypodyn submit``). Every command takes ``--json``;
tables on a pipe are never wrapped."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import typer

from service.cli.common import console, err_console, fail, print_json
from service.cli.server import JsonOpt, ServerOpt, TokenOpt, client_session

if TYPE_CHECKING:
    from matplotlib.figure import Figure

studies_app = typer.Typer(help="A project's studies on a server: list, show, cancel, resubmit, "
                               "plot.", no_args_is_help=True)
runs_app = typer.Typer(help="One run of a study on a server.", no_args_is_help=True)

StudyArg = Annotated[str, typer.Argument(help="study id")]


def register(app: typer.Typer) -> None:
    """Add ``studies`` and ``runs`` to the ``hypodyn`` command line."""
    app.add_typer(studies_app, name="studies")
    app.add_typer(runs_app, name="runs")


def _cell(value: Any) -> str:
    """A table cell: floats to 4 significant digits, None as ``-``."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _when(iso: str | None) -> str:
    """An API time (ISO 8601, UTC) to the second: ``2026-12-17T22:50:15Z``; ``-`` for none."""
    return "-" if not iso else f"{iso[:19]}Z"


def _progress(study: dict[str, Any]) -> str:
    p = study["progress"]
    return (f"{p['succeeded']}/{study['n_runs']} runs succeeded, "
            f"{p['points_done']}/{p['points_total']} points")


@studies_app.command("list")
def list_studies(server: ServerOpt, token: TokenOpt, json: JsonOpt = False) -> None:
    """The project's studies, newest first: id, name, state, runs, created, finished."""
    from rich.table import Table

    with client_session(server, token) as client:
        rows = client.studies()
    if json:
        print_json(rows)
        return
    table = Table(title=f"{len(rows)} studies")
    for col in ("id", "name", "state", "runs", "created", "finished"):
        table.add_column(col, justify="right" if col == "runs" else "left")
    for s in rows:
        table.add_row(s["id"], s["name"] or "-", s["state"], str(s["n_runs"]),
                      _when(s["created"]), _when(s["finished"]))
    console.print(table)


@studies_app.command("show")
def show_study(study_id: StudyArg, server: ServerOpt, token: TokenOpt,
               json: JsonOpt = False) -> None:
    """A study (state, progress, spec) and the table of its runs: index, parameters, state,
    points, error."""
    from rich.table import Table

    with client_session(server, token) as client:
        study = client.study(study_id)
        runs = client.runs(study_id)
    if json:
        print_json({"study": study, "runs": runs})
        return
    spec = study["spec"]
    err_console.print(f"study {study['id']} ({study['name'] or 'unnamed'}): {study['state']}, "
                      f"{_progress(study)}; analysis {spec['analysis']['kind']}, mesh "
                      f"{spec['mesh']['kind']}, design {study['design_id']}", highlight=False)
    parameters = list(dict.fromkeys(k for r in runs for k in r["parameters"]))
    table = Table(title=f"study {study['id']}: {len(runs)} runs, {study['state']}")
    for col in ("run", *parameters, "state", "points", "attempts", "id", "error"):
        table.add_column(col, justify="left" if col in ("state", "id", "error") else "right")
    for r in sorted(runs, key=lambda r: r["index"]):
        table.add_row(str(r["index"]), *(_cell(r["parameters"].get(p)) for p in parameters),
                      r["state"], f"{r['points_done']}/{r['points_total']}",
                      str(r["attempts"]), r["id"], (r["error"] or "").splitlines()[0]
                      if r["error"] else "")
    console.print(table)


@studies_app.command("cancel")
def cancel_study(study_id: StudyArg, server: ServerOpt, token: TokenOpt,
                 json: JsonOpt = False) -> None:
    """Cancel a study; prints its state (cancelled once no run is live).

    Runs no worker holds stop now, running runs after their current chunk."""
    with client_session(server, token) as client:
        study = client.cancel(study_id)
    if json:
        print_json(study)
        return
    typer.echo(study["state"])
    state = study["state"]
    what = ({"completed": "had completed already, nothing to cancel",
             "failed": "had failed already, nothing to cancel", "cancelled": "cancelled"}
            .get(state, f"cancellation requested, still {state} until its running chunks end"))
    err_console.print(f"study {study['id']} {what} ({_progress(study)})", highlight=False)


@studies_app.command("resubmit")
def resubmit_study(study_id: StudyArg, server: ServerOpt, token: TokenOpt,
                   json: JsonOpt = False) -> None:
    """Queue the study's failed runs again; prints how many."""
    with client_session(server, token) as client:
        n = client.resubmit(study_id)
    if json:
        print_json({"id": study_id, "resubmitted": n})
        return
    typer.echo(str(n))
    err_console.print(f"study {study_id}: {n} failed runs queued again", highlight=False)


#: Point columns of an overlay curve (SI units), as the study's results table names them.
_CURVE_COLUMNS = ("dte_rms", "dynamic_force_rms", "dynamic_factor", "max_pair_force")


def overlay_figure(study: dict[str, Any], rows: list[dict[str, Any]],
                   color_by: str | None) -> Figure:
    """The study's runs overlaid against mesh frequency (:func:`service.plots.
    sweep_overlay_figure`), from its results table ``rows``; coloured by the parameter
    ``color_by`` (default the first varied one)."""
    import numpy as np

    from service.plots import OverlayCurve, sweep_overlay_figure

    parameters = list(dict.fromkeys(k for r in rows for k in r["parameters"]))
    if color_by is None:
        color_by = parameters[0] if parameters else "run"
    elif color_by != "run" and color_by not in parameters:
        fail(f"--color-by: {color_by!r} is not a parameter of study {study['id']} (its "
             f"parameters: {', '.join(parameters) or 'none'}; or 'run')")
    curves: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for r in rows:
        curves.setdefault((r["run_index"], r["direction"]), []).append(r)

    def column(points: list[dict[str, Any]], name: str) -> Any:
        return np.array([np.nan if p[name] is None else p[name] for p in points], float)

    overlay = []
    for (index, direction), points in sorted(curves.items()):
        points.sort(key=lambda p: p["mesh_frequency_hz"])
        value = index if color_by == "run" else points[0]["parameters"].get(color_by)
        overlay.append(OverlayCurve(
            run_index=index, value=value, direction=direction,
            mesh_frequency_hz=column(points, "mesh_frequency_hz"),
            **{name: column(points, name) for name in _CURVE_COLUMNS}))
    runs = len({i for i, _ in curves})
    return sweep_overlay_figure(
        overlay, color_by=color_by, title=f"study {study['name'] or study['id']}",
        subtitle=f"{runs} runs, coloured by {color_by}; study {study['id']}")


@studies_app.command("plot")
def plot_study(
    study_id: StudyArg,
    server: ServerOpt,
    token: TokenOpt,
    out: Annotated[Path, typer.Option("--out", help="write the PNG here")],
    color_by: Annotated[str | None, typer.Option(
        "--color-by", help="colour the runs by this parameter (a design field path of the "
                           "study's space, or 'run'); default the first")] = None,
) -> None:
    """Overlay plot of every run's sweep (DTE, net dynamic force, dynamic factor, per-tooth
    peak force against mesh frequency) as a PNG; a study of modes has no sweep to plot."""
    from service.cli.common import save_figure

    if out.suffix.lower() != ".png":
        fail(f"--out must end in .png, not {out.suffix!r}")
    with client_session(server, token) as client:
        study = client.study(study_id)
        kind = study["spec"]["analysis"]["kind"]
        if kind == "modes":
            fail(f"study {study_id} computes modes: it has no sweep to plot (hypodyn studies "
                 "show lists its runs)")
        rows = client.results(study_id)
    if not rows:
        fail(f"study {study_id} ({study['state']}) has no results yet")
    save_figure(overlay_figure(study, rows, color_by), out)


#: KPI columns ``hypodyn studies kpis`` shows in its table (the file and --json have all).
_KPI_TABLE = ("max_dte_rms", "max_dte_rms_hz", "max_dte_peak_to_peak", "max_dynamic_force_rms",
              "max_dynamic_factor", "max_pair_force", "contact_loss", "jumps",
              "hysteresis_width_hz")
_DURABILITY_TABLE = ("min_safety_factor_bending", "min_safety_factor_contact",
                     "max_damage_per_block")


@studies_app.command("kpis")
def study_kpis(
    study_id: StudyArg,
    server: ServerOpt,
    token: TokenOpt,
    filter: Annotated[list[str] | None, typer.Option(
        "--filter", help="keep runs matching 'column op value' (repeat for AND): a KPI "
                         "column, index, state, contact_loss or param.<field path>, SI "
                         "units, e.g. max_dte_rms>2e-6 or param.operating.pinion_torque>=100"
    )] = None,
    sort: Annotated[str, typer.Option(
        "--sort", help="column to sort on (index, state, a KPI or param.<path>)")] = "index",
    order: Annotated[Literal["asc", "desc"], typer.Option(
        "--order", help="sort order (missing values last either way)")] = "asc",
    out: Annotated[Path | None, typer.Option(
        "--out", help="write the whole table here instead (.csv or .parquet; units and "
                      "provenance in the Parquet metadata)")] = None,
    json: JsonOpt = False,
) -> None:
    """One row per run: index, parameters, state and its figures of merit (max DTE RMS and
    peak-to-peak and their frequencies, max dynamic force and factor, max tooth-pair force,
    contact loss, jumps, hysteresis; min safety factors and max damage once a durability
    analysis ran). SI units."""
    from rich.table import Table

    if out is not None and out.suffix.lower() not in (".csv", ".parquet"):
        fail(f"--out must end in .csv or .parquet, not {out.suffix!r}")
    with client_session(server, token) as client:
        if out is not None:
            client.export_kpis(study_id, out, filters=filter or [], sort=sort, order=order)
            err_console.print(f"wrote {out}", highlight=False)
            return
        rows = client.kpis(study_id, filter or [], sort=sort, order=order)
    if json:
        print_json(rows)
        return
    params = list(dict.fromkeys(k for r in rows for k in r if k.startswith("param.")))
    kpis = [*_KPI_TABLE, *(k for k in _DURABILITY_TABLE
                           if any(r.get(k) is not None for r in rows))]
    table = Table(title=f"study {study_id}: {len(rows)} runs (SI units)")
    for col in ("run", *params, "state", *kpis):
        table.add_column(col.removeprefix("param."), justify="left" if col == "state"
                         else "right")
    for r in rows:
        table.add_row(str(r["index"]), *(_cell(r.get(p)) for p in params), r["state"],
                      *(_cell(r.get(k)) for k in kpis))
    console.print(table)


@runs_app.command("show")
def show_run(
    run_id: Annotated[str, typer.Argument(help="run id (hypodyn studies show lists them)")],
    server: ServerOpt,
    token: TokenOpt,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="write the run's frequency-response PNG (the server's) here")] = None,
    json: JsonOpt = False,
) -> None:
    """A run: parameters, state, attempts, summary, error, and the table of its points."""
    from rich.table import Table

    with client_session(server, token) as client:
        run = client.run(run_id)
        points = client.run_points(run_id)
        if plot is not None:
            if not points:
                fail(f"run {run_id} ({run['state']}) has no points to plot")
            client.run_plot(run_id, plot)
            err_console.print(f"wrote {plot}", highlight=False)
    if json:
        print_json({"run": run, "points": points})
        return
    params = ", ".join(f"{k}={_cell(v)}" for k, v in run["parameters"].items()) or "as designed"
    err_console.print(f"run {run['index']} of study {run['study_id']} ({params}): "
                      f"{run['state']}, {run['points_done']}/{run['points_total']} points, "
                      f"{run['attempts']} attempts"
                      + (f"; error: {run['error']}" if run["error"] else ""), highlight=False)
    if not points:  # a run of modes: its summary holds the results
        if run.get("summary"):
            print_json(run["summary"])
        return
    columns = ("direction", "point_index", "mesh_frequency_hz", "status", "dte_rms",
               "dte_peak_to_peak", "dynamic_force_rms", "dynamic_factor", "regime")
    table = Table(title=f"run {run['id']}: {len(points)} points")
    for col in columns:
        table.add_column(col, justify="right")
    for p in points:
        table.add_row(*(_cell(p.get(c)) for c in columns))
    console.print(table)
