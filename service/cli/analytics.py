"""``hypodyn sensitivity`` (Sobol' or Morris indices of a KPI over a saltelli or morris study)
and ``hypodyn export --optuna`` (a study's runs as completed Optuna trials, for
optuna-dashboard), against a server (``--server``/``--token`` or ``HYPODYN_SERVER``/
``HYPODYN_TOKEN``, as ``hypodyn submit``)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from service.cli.common import console, err_console, fail, print_json
from service.cli.server import JsonOpt, ServerOpt, TokenOpt, client_session

if TYPE_CHECKING:
    import optuna

StudyArg = Annotated[str, typer.Argument(help="study id")]
#: What to install when optuna is missing.
OPTUNA_MISSING = "optuna is not installed: pip install 'hypodyn[optuna]'"


def register(app: typer.Typer) -> None:
    """Add ``sensitivity`` and ``export`` to the ``hypodyn`` command line."""
    app.command("sensitivity")(sensitivity)
    app.command("export")(export)


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def sensitivity(
    study_id: StudyArg,
    server: ServerOpt,
    token: TokenOpt,
    kpi: Annotated[str, typer.Option("--kpi", help="the KPI analysed, a column of "
                                                   "'hypodyn studies kpis' (e.g. max_dte_rms)")],
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="write the bar plot (PNG, the server's) here")] = None,
    json: JsonOpt = False,
) -> None:
    """Sensitivity indices of a KPI over a saltelli or morris study.

    Sobol' S1 and ST with confidence half-widths (and S2 per pair) for a saltelli study,
    Morris mu, mu*, sigma and mu*'s confidence for a morris study, computed by the server
    with SALib from the stored KPIs; every run must have succeeded."""
    from rich.table import Table

    with client_session(server, token) as client:
        result = client.sensitivity(study_id, kpi)
        if plot is not None:
            client.sensitivity_plot(study_id, kpi, plot)
            err_console.print(f"wrote {plot}", highlight=False)
    if json:
        print_json(result)
        return
    names = (("S1", "S1_conf", "ST", "ST_conf") if result["method"] == "saltelli"
             else ("mu", "mu_star", "sigma", "mu_star_conf"))
    table = Table(title=f"{result['method']} indices of {kpi}: {result['runs']} runs, "
                        f"{result['conf_level']:.0%} confidence")
    for col in ("parameter", *names):
        table.add_column(col, justify="left" if col == "parameter" else "right")
    for path in result["parameters"]:
        table.add_row(path, *(_cell(result["indices"][path][n]) for n in names))
    console.print(table)
    if result.get("second_order"):
        pairs = Table(title="second-order indices")
        for col in ("parameters", "S2", "S2_conf"):
            pairs.add_column(col, justify="left" if col == "parameters" else "right")
        for p in result["second_order"]:
            pairs.add_row(" × ".join(p["parameters"]), _cell(p["S2"]), _cell(p["S2_conf"]))
        console.print(pairs)


def trial_distributions(space: dict[str, Any], rows: list[dict[str, Any]]
                        ) -> dict[str, tuple[float, float]]:
    """Per parameter path, the (low, high) of its Optuna ``FloatDistribution``: a sampled
    space's bounds (widened to any rounded value of an integer field), the least and largest
    value of a list or grid; SI units."""
    out: dict[str, tuple[float, float]] = {}
    for path, given in (space.get("parameters") or {}).items():
        values = [float(r[f"param.{path}"]) for r in rows if r.get(f"param.{path}") is not None]
        bounds = [float(given["low"]), float(given["high"])] if isinstance(given, dict) \
            else [float(v) for v in given]
        out[path] = (min(bounds + values), max(bounds + values))
    return out


def optuna_trials(space: dict[str, Any], rows: list[dict[str, Any]], kpis: list[str]
                  ) -> list[optuna.trial.FrozenTrial]:
    """One trial per run of a KPI table (``hypodyn studies kpis`` rows): COMPLETE with the
    KPIs as values when the run succeeded and has every one, else FAIL; params are the run's
    parameters, user attributes its run id, index and state."""
    import optuna

    bounds = trial_distributions(space, rows)
    distributions = {p: optuna.distributions.FloatDistribution(lo, hi)
                     for p, (lo, hi) in bounds.items()}
    trials = []
    for r in sorted(rows, key=lambda r: int(r["index"])):
        values = [r.get(k) for k in kpis]
        complete = r["state"] == "succeeded" and all(
            v is not None and math.isfinite(float(v)) for v in values)
        attrs = {"hypodyn_run_id": str(r["run_id"]), "hypodyn_index": int(r["index"]),
                 "hypodyn_state": r["state"]}
        if r["state"] == "succeeded" and not complete:
            attrs["missing_kpis"] = [k for k, v in zip(kpis, values, strict=True) if v is None]
        trials.append(optuna.trial.create_trial(
            state=optuna.trial.TrialState.COMPLETE if complete else optuna.trial.TrialState.FAIL,
            values=[float(v) for v in values if v is not None] if complete else None,
            params={p: float(r[f"param.{p}"]) for p in bounds},
            distributions=dict(distributions), user_attrs=attrs))
    return trials


def export(
    study_id: StudyArg,
    server: ServerOpt,
    token: TokenOpt,
    optuna_storage: Annotated[str, typer.Option(
        "--optuna", help="Optuna storage URL to write the runs into as trials, e.g. "
                         "sqlite:///study.db (open it with optuna-dashboard)")],
    kpi: Annotated[list[str] | None, typer.Option(
        "--kpi", help="objective (minimized), a KPI column; repeat for several "
                      "(default max_dte_rms)")] = None,
    study_name: Annotated[str | None, typer.Option(
        "--study-name", help="name of the Optuna study (default the hypodyn study's name "
                             "and id)")] = None,
    json: JsonOpt = False,
) -> None:
    """Write a study's runs as Optuna trials (for optuna-dashboard).

    Parameters → KPI values (each minimized): one COMPLETE trial per succeeded run (FAIL for
    the others), so optuna-dashboard's importance, parallel-coordinate and contour plots work
    on a hypodyn study. Needs the optuna extra: pip install 'hypodyn[optuna]'."""
    from rich.markup import escape

    try:
        import optuna
    except ImportError:
        fail(escape(OPTUNA_MISSING))
    objectives = list(dict.fromkeys(kpi or ["max_dte_rms"]))
    with client_session(server, token) as client:
        study = client.study(study_id)
        rows = client.kpis(study_id)
    unknown = [k for k in objectives if rows and k not in rows[0]]
    if unknown:
        known = [k for k in rows[0] if k not in ("run_id", "index", "state", "reused_from")
                 and not k.startswith("param.")]
        fail(escape(f"--kpi: unknown KPI {unknown[0]!r}; one of: {', '.join(known)}"))
    name = study_name or (f"{study['name']} ({study['id']})" if study["name"] else study["id"])
    trials = optuna_trials(study["spec"]["space"], rows, objectives)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        target = optuna.create_study(storage=optuna_storage, study_name=name,
                                     directions=["minimize"] * len(objectives))
    except optuna.exceptions.DuplicatedStudyError:
        fail(escape(f"{optuna_storage} already has a study named {name!r}; give "
                    "--study-name"))
    with warnings.catch_warnings():  # experimental since Optuna 3.2, the dashboard shows them
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        target.set_metric_names(objectives)
    target.set_user_attr("hypodyn_study_id", study["id"])
    target.set_user_attr("hypodyn_space_kind", study["spec"]["space"].get("kind", "list"))
    target.add_trials(trials)
    complete = sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    summary = {"storage": optuna_storage, "study_name": name, "objectives": objectives,
               "trials": len(trials), "complete": complete}
    if json:
        print_json(summary)
        return
    err_console.print(f"wrote {len(trials)} trials ({complete} complete) of study {study['id']} "
                      f"to {optuna_storage} as Optuna study {name!r}; view it with "
                      f"optuna-dashboard {optuna_storage}", highlight=False)
