"""``hypodyn serve``, ``hypodyn admin …`` and the client commands ``submit``, ``status``,
``results`` and ``durability-remote``, which talk to a server given by ``--server``/``--token``
or ``HYPODYN_SERVER``/``HYPODYN_TOKEN``.

A study file is JSON: ``{"design": <design object or path>, "spec": <StudySpec>}``, or
``"design_id"`` instead of ``"design"``; an optional ``"ltca": <path>`` is uploaded for the
design and becomes ``spec.mesh.ltca_dataset_id``. Paths are relative to the study file.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from service.cli.common import console, err_console, fail, print_json, read_text

if TYPE_CHECKING:  # the client (httpx) is imported by the commands that use it
    from service.client import HypodynClient

admin_app = typer.Typer(help="Projects and their API tokens (acts on the database directly).",
                        no_args_is_help=True)

ServerOpt = Annotated[str, typer.Option("--server", envvar="HYPODYN_SERVER",
                                        help="server URL, e.g. http://127.0.0.1:8000")]
TokenOpt = Annotated[str, typer.Option("--token", envvar="HYPODYN_TOKEN",
                                       help="the project's API token")]
JsonOpt = Annotated[bool, typer.Option("--json", help="print JSON on stdout")]


def register(app: typer.Typer) -> None:
    """Add the server, admin and client commands to the ``hypodyn`` app."""
    app.command("serve")(serve)
    app.add_typer(admin_app, name="admin")
    app.command("submit")(submit)
    app.command("status")(status)
    app.command("results")(results)
    app.command("durability-remote")(durability_remote)


# --------------------------------------------------------------------------------------------
# Server and admin
# --------------------------------------------------------------------------------------------


def serve(
    host: Annotated[str, typer.Option("--host", help="interface to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", help="TCP port")] = 8000,
    log_level: Annotated[str, typer.Option("--log-level", help="uvicorn log level")] = "info",
) -> None:
    """Run the API server, and in embedded mode the in-process worker pool.

    Settings come from HYPODYN_* variables (no broker: embedded). The database is migrated to
    the current schema first."""
    import uvicorn

    from service.api.app import create_app
    from service.db.migrations import upgrade_database
    from service.runtime import RuntimeUnavailable, load_runtime
    from service.settings import Settings

    settings = Settings()
    try:
        runtime = load_runtime()
    except RuntimeUnavailable as exc:
        fail(str(exc))
    upgrade_database(settings)
    runtime.attach(settings)  # embedded: the pool and its reaper; distributed: the producer
    app = create_app(settings)
    # uvicorn re-raises SIGTERM after its graceful shutdown, so a finally would never run:
    # stop the pool (letting running chunks finish) in the app's own shutdown instead
    app.router.add_event_handler("shutdown", runtime.detach)
    try:
        uvicorn.run(app, host=host, port=port, log_level=log_level)
    finally:
        runtime.detach()


@admin_app.command("create-project")
def create_project(name: Annotated[str, typer.Argument(help="unique project name")],
                   json: JsonOpt = False) -> None:
    """Create a project; prints its id."""
    from sqlalchemy.exc import IntegrityError

    from service import auth
    from service.db.migrations import upgrade_database
    from service.db.session import write_session
    from service.settings import Settings

    settings = Settings()
    upgrade_database(settings)
    try:
        with write_session(settings) as session:
            project = auth.create_project(session=session, name=name)
    except IntegrityError:
        fail(f"a project named {name!r} exists already")
    if json:
        print_json({"id": str(project.id), "name": project.name})
    else:
        typer.echo(str(project.id))


@admin_app.command("create-token")
def create_token(
    project_name: Annotated[str, typer.Argument(help="the project's name")],
    label: Annotated[str, typer.Option("--label", help="what the token is for")] = "",
) -> None:
    """Create an API token for a project and print it, once: only its hash is stored."""
    from service import auth
    from service.db.migrations import upgrade_database
    from service.db.session import write_session
    from service.settings import Settings

    settings = Settings()
    upgrade_database(settings)
    with write_session(settings) as session:
        project = auth.get_project_by_name(session=session, name=project_name)
        if project is None:
            fail(f"no project named {project_name!r} (create it with hypodyn admin "
                 "create-project)")
        _, token = auth.create_token(session=session, project=project, label=label)
    typer.echo(token)
    err_console.print("store this token now: it cannot be shown again", highlight=False)


# --------------------------------------------------------------------------------------------
# Client commands
# --------------------------------------------------------------------------------------------


@contextmanager
def _client(server: str, token: str) -> Iterator[HypodynClient]:
    """A client whose errors become a CLI failure naming the server's reason."""
    import httpx

    from service.client import HypodynClient, HypodynError

    try:
        with HypodynClient(server, token) as client:
            yield client
    except HypodynError as exc:
        fail(str(exc), code=2 if exc.status_code < 500 else 1)
    except httpx.HTTPError as exc:
        fail(f"cannot reach {server}: {exc}", code=1)


def _study_file(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(read_text(path, "study file"))
    except json.JSONDecodeError as exc:
        fail(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")
    if not isinstance(doc, dict) or "spec" not in doc or ("design" in doc) == (
            "design_id" in doc):
        fail(f"{path}: a study file is an object with 'spec' and one of 'design', 'design_id'")
    unknown = sorted(set(doc) - {"design", "design_id", "spec", "ltca"})
    if unknown:
        fail(f"{path}: unknown keys {unknown}; allowed: design, design_id, spec, ltca")
    return doc


def submit(
    study_file: Annotated[Path, typer.Argument(help="study file (JSON): design, spec, ltca")],
    server: ServerOpt,
    token: TokenOpt,
    idempotency_key: Annotated[str | None, typer.Option(
        "--idempotency-key", help="retry-safe: the same key returns the same study")] = None,
    wait: Annotated[bool, typer.Option("--wait", help="wait until the study ends")] = False,
    timeout: Annotated[float, typer.Option("--timeout", help="--wait limit, s")] = 3600.0,
    json: JsonOpt = False,
) -> None:
    """Submit a study; prints its id (or, with --json, the study)."""
    from service.lifecycle import StudyState

    doc = _study_file(study_file)
    spec = dict(doc["spec"])
    with _client(server, token) as client:
        if "design" in doc:
            design = doc["design"]
            source = study_file.parent / design if isinstance(design, str) else design
            design_id = client.create_design(source)["id"]
        else:
            design_id = doc["design_id"]
        if "ltca" in doc:
            dataset = client.upload_ltca(design_id, study_file.parent / doc["ltca"])
            spec["mesh"] = {**spec.get("mesh", {}), "kind": "ltca",
                            "ltca_dataset_id": dataset["id"]}
        study = client.submit_study(design_id, spec, idempotency_key=idempotency_key)
        if wait:
            study = client.wait(study["id"], timeout=timeout)
    if json:
        print_json(study)
    else:
        typer.echo(study["id"])
    if wait and study["state"] != StudyState.completed:
        raise typer.Exit(1)


def status(study_id: Annotated[str, typer.Argument(help="study id")], server: ServerOpt,
           token: TokenOpt, json: JsonOpt = False) -> None:
    """A study's state and the count of its runs in each state."""
    from rich.table import Table

    from service.lifecycle import RunState

    with _client(server, token) as client:
        study = client.study(study_id)
    if json:
        print_json(study)
        return
    p = study["progress"]
    table = Table(title=f"study {study['id']} ({study['name'] or 'unnamed'}): {study['state']}")
    states = [state.value for state in RunState]
    for col in ("runs", *states, "points"):
        table.add_column(col, justify="right")
    table.add_row(str(study["n_runs"]), *(str(p[k]) for k in states),
                  f"{p['points_done']}/{p['points_total']}")
    console.print(table)


#: Columns of the results table printed on the terminal (all of them go to --out and --json).
SHOWN_COLUMNS = ("run_index", "direction", "point_index", "mesh_frequency_hz", "status",
                 "dte_peak_to_peak", "dynamic_force_rms", "dynamic_factor", "regime")


def results(
    study_id: Annotated[str, typer.Argument(help="study id")],
    server: ServerOpt,
    token: TokenOpt,
    filter: Annotated[list[str] | None, typer.Option(
        "--filter", help="column op value, SI units (repeat for AND), e.g. "
                         "dte_peak_to_peak>2e-6")] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", help="write every column here: .csv or .parquet")] = None,
    json: JsonOpt = False,
) -> None:
    """The study's results table (every run's points), optionally filtered."""
    from rich.table import Table

    if out is not None and out.suffix.lower() not in (".csv", ".parquet"):
        fail(f"--out must end in .csv or .parquet, not {out.suffix!r}")
    filters = filter or []
    with _client(server, token) as client:
        if out is not None and not filters:
            client.export(study_id, out)  # the server's bulk export, with its provenance
            err_console.print(f"wrote {out}", highlight=False)
            return
        rows = client.results(study_id, filters)
        if out is not None:
            study = client.study(study_id)
            _write_rows(rows, out, study, client.design(study["design_id"]), filters)
            err_console.print(f"wrote {out} ({len(rows)} rows)", highlight=False)
            return
    if json:
        print_json(rows)
        return
    table = Table(title=f"study {study_id}: {len(rows)} points")
    for col in SHOWN_COLUMNS:
        table.add_column(col, justify="right")
    for row in rows:
        table.add_row(*("" if row[c] is None else f"{row[c]:.4g}" if isinstance(row[c], float)
                        else str(row[c]) for c in SHOWN_COLUMNS))
    console.print(table)


def _write_rows(rows: list[dict[str, Any]], out: Path, study: dict[str, Any],
                design: dict[str, Any], filters: list[str]) -> None:
    """Filtered rows as the server's export would write them, provenance included."""
    from service.export import api_point_record, encode, hypodyn_version, points_table

    meta = {"hypodyn.version": hypodyn_version(), "hypodyn.study_id": study["id"],
            "hypodyn.study_name": study["name"], "hypodyn.design_id": design["id"],
            "hypodyn.design_hash": design["content_hash"],
            "hypodyn.filters": json.dumps(filters)}
    table = points_table((api_point_record(r) for r in rows), meta)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(encode(table, "csv" if out.suffix.lower() == ".csv" else "parquet"))


def _request_file(path: Path) -> dict[str, Any]:
    try:
        body = json.loads(read_text(path, "request file"))
    except json.JSONDecodeError as exc:
        fail(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")
    if not isinstance(body, dict):
        fail(f"{path}: a durability request is a JSON object")
    return body


#: Columns of the worst-tooth table printed by ``durability-remote``.
WORST_COLUMNS = ("miner", "member", "flank", "mode", "tooth", "damage_per_block", "life_h",
                 "safety_factor", "max_stress_pa")


def durability_remote(
    target_id: Annotated[str, typer.Argument(help="study id (every run), or a run id")],
    server: ServerOpt,
    token: TokenOpt,
    request: Annotated[Path | None, typer.Option(
        "--request", help="JSON body: duty, material, stress_factors, required_life_h, "
                          "wear_coefficient, miner_variants, block_duration_s")] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", help="write the damage table here: .csv or .parquet")] = None,
    timeout: Annotated[float, typer.Option("--timeout", help="wait limit, s")] = 600.0,
    json: JsonOpt = False,
) -> None:
    """Durability on the server: queue an analysis of a finished study (or run), wait for the
    worker, print the worst tooth per Miner variant, member, flank and mode, write the damage
    table. The local `hypodyn durability FILE` reads a per-tooth Parquet file instead."""
    from rich.table import Table

    from service.lifecycle import AnalysisState

    if out is not None and out.suffix.lower() not in (".csv", ".parquet"):
        fail(f"--out must end in .csv or .parquet, not {out.suffix!r}")
    body = _request_file(request) if request is not None else {}
    from service.client import HypodynError

    with _client(server, token) as client:
        try:
            analysis = client.durability(target_id, body, timeout=timeout)
        except HypodynError as exc:
            fail(str(exc), code=1 if exc.status_code >= 500 else 2)
        if analysis["state"] == AnalysisState.succeeded and out is not None:
            client.export_durability(analysis["id"], out)
            err_console.print(f"wrote {out}", highlight=False)
    if json:
        print_json(analysis)
    elif analysis["state"] == AnalysisState.succeeded:
        summary = analysis["summary"]
        table = Table(title=f"durability {analysis['id']}: worst teeth per block of "
                            f"{summary['block_duration_s'] / 3600:g} h")
        for col in WORST_COLUMNS:
            table.add_column(col, justify="right")
        for row in summary["worst"]:
            table.add_row(*("∞" if row[c] is None else f"{row[c]:.4g}"
                            if isinstance(row[c], float) else str(row[c])
                            for c in WORST_COLUMNS))
        console.print(table)
    if analysis["state"] != AnalysisState.succeeded:
        err_console.print(f"durability {analysis['id']} {analysis['state']}: "
                          f"{analysis['error']}", highlight=False)
        raise typer.Exit(1)
