"""``hypodyn serve``, ``hypodyn admin …`` and the client commands ``submit``, ``status``,
``results`` and ``durability-remote``, which talk to a server given by ``--server``/``--token``
or ``HYPODYN_SERVER``/``HYPODYN_TOKEN``.

A study file is JSON: ``{"design": <design object or path>, "spec": <StudySpec>}``, or
``"design_id"`` instead of ``"design"``; an optional ``"ltca": <path>`` is uploaded for the
design and becomes ``spec.mesh.ltca_dataset_id``. Paths are relative to the study file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from service.cli.common import client_errors, console, err_console, fail, print_json, read_text

if TYPE_CHECKING:  # the client (httpx) is imported by the commands that use it
    from service.client import HypodynClient

admin_app = typer.Typer(help="Projects and their API tokens (acts on the database directly).",
                        no_args_is_help=True)

ServerOpt = Annotated[str, typer.Option("--server", envvar="HYPODYN_SERVER",
                                        help="server URL, e.g. http://127.0.0.1:8000")]
TokenOpt = Annotated[str, typer.Option("--token", envvar="HYPODYN_TOKEN",
                                       help="the project's API token")]
JsonOpt = Annotated[bool, typer.Option("--json", help="print JSON on stdout")]
#: Seconds an idle keep-alive connection stays open (uvicorn's default is 5): a client that
#: reuses a connection just as the server closes it sees a reset, so close them rarely.
KEEP_ALIVE_S = 75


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
    workers: Annotated[int, typer.Option(
        "--workers", min=1, help="server processes; more than 1 only in distributed mode "
                                 "(PostgreSQL and a broker): embedded, one process owns the "
                                 "worker pool")] = 1,
) -> None:
    """Run the API server, and in embedded mode the in-process worker pool.

    Settings come from HYPODYN_* variables (no broker: embedded). The database is migrated to
    the current schema first. With ``--workers N`` (distributed mode only) N processes share
    the port, each sending work through its own Celery producer."""
    import uvicorn

    from service.api.app import create_app
    from service.db.migrations import upgrade_database
    from service.runtime import RuntimeUnavailable, load_runtime
    from service.settings import Settings

    settings = Settings()
    if workers > 1 and (settings.mode != "distributed"
                        or settings.database.startswith("sqlite")):
        fail(f"--workers {workers}: several server processes need distributed mode "
             "(HYPODYN_BROKER_URL and a PostgreSQL HYPODYN_DATABASE_URL); in embedded mode "
             "one process owns the worker pool and the SQLite file", code=2)
    try:
        runtime = load_runtime()
    except RuntimeUnavailable as exc:
        fail(str(exc))
    upgrade_database(settings)
    if workers > 1:  # each process builds its app and registers its producer (served_app)
        import os
        import shutil
        import tempfile

        # one /metrics over all the processes: prometheus-client's multiprocess mode, in a
        # fresh directory unless one is given (docs/operations.md §1)
        own = None
        if not os.environ.get("PROMETHEUS_MULTIPROC_DIR"):
            own = os.environ["PROMETHEUS_MULTIPROC_DIR"] = tempfile.mkdtemp(
                prefix="hypodyn-metrics-")
        try:
            uvicorn.run("service.cli.server:served_app", factory=True, host=host, port=port,
                        log_level=log_level, workers=workers,
                        timeout_keep_alive=KEEP_ALIVE_S)
        finally:
            if own is not None:
                shutil.rmtree(own, ignore_errors=True)
        return
    runtime.attach(settings)  # embedded: the pool and its reaper; distributed: the producer
    app = create_app(settings)
    # uvicorn re-raises SIGTERM after its graceful shutdown, so a finally would never run:
    # stop the pool (letting running chunks finish) in the app's own shutdown instead
    app.router.add_event_handler("shutdown", runtime.detach)
    try:
        uvicorn.run(app, host=host, port=port, log_level=log_level,
                    timeout_keep_alive=KEEP_ALIVE_S)
    finally:
        runtime.detach()


def served_app() -> Any:
    """The app of one ``hypodyn serve --workers N`` process (a uvicorn factory): Settings from
    the environment, the Celery producer registered, released at shutdown."""
    from service.api.app import create_app
    from service.runtime import load_runtime
    from service.settings import Settings

    settings = Settings()
    runtime = load_runtime()
    runtime.attach(settings)
    app = create_app(settings)
    app.router.add_event_handler("shutdown", runtime.detach)
    return app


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
    read_only: Annotated[bool, typer.Option(
        "--read-only", help="GET and HEAD only: reads results, cannot submit work")] = False,
    expires_in: Annotated[str | None, typer.Option(
        "--expires-in", metavar="DAYS|DATE",
        help="expire after DAYS days, or at an ISO date/time (UTC unless given)")] = None,
) -> None:
    """Create an API token for a project and print it, once: only its hash is stored."""
    from service import auth
    from service.db.migrations import upgrade_database
    from service.db.session import write_session
    from service.settings import Settings

    expires_at = _expiry(expires_in) if expires_in is not None else None
    settings = Settings()
    upgrade_database(settings)
    with write_session(settings) as session:
        project = auth.get_project_by_name(session=session, name=project_name)
        if project is None:
            fail(f"no project named {project_name!r} (create it with hypodyn admin "
                 "create-project)")
        row, token = auth.create_token(session=session, project=project, label=label,
                                       scope=auth.READ_ONLY if read_only else auth.READ_WRITE,
                                       expires_at=expires_at)
    typer.echo(token)
    until = f", expires {_when(row.expires_at)}" if row.expires_at is not None else ""
    err_console.print(f"token {row.id} ({row.scope}{until}): store it now, it cannot be "
                      "shown again", highlight=False)


def _expiry(text: str) -> datetime:
    """``--expires-in``: a number of days from now, or an ISO date or date-time (UTC unless
    it names its offset; a date means its midnight UTC)."""
    now = datetime.now(UTC)
    try:
        days = float(text)
    except ValueError:
        try:
            when = datetime.fromisoformat(text)
        except ValueError:
            fail(f"--expires-in: {text!r} is neither a number of days nor an ISO date "
                 "(2027-01-31 or 2027-01-31T12:00:00+00:00)")
        when = when if when.tzinfo is not None else when.replace(tzinfo=UTC)
    else:
        if not math.isfinite(days) or days <= 0 or days > 36_500:
            fail(f"--expires-in: {text!r} days must be a positive number of at most 36500")
        when = now + timedelta(days=days)
    if when <= now:
        fail(f"--expires-in: {when.isoformat()} is in the past")
    return when


def _when(t: datetime | None) -> str:
    """A stored time as ISO 8601 UTC to the second, or ``-``."""
    from service.auth import utc

    aware = utc(t)
    return aware.astimezone(UTC).isoformat(timespec="seconds") if aware is not None else "-"


@admin_app.command("list-tokens")
def list_tokens(
    project_name: Annotated[str | None, typer.Argument(
        help="only this project's tokens (default: every project's)")] = None,
    json: JsonOpt = False,
) -> None:
    """List tokens: id, project, label, scope, created, expires, last used, state (never the
    token itself, which is not stored)."""
    from service import auth
    from service.db.migrations import upgrade_database
    from service.db.session import write_session
    from service.settings import Settings

    settings = Settings()
    upgrade_database(settings)
    with write_session(settings) as session:
        project = None
        if project_name is not None:
            project = auth.get_project_by_name(session=session, name=project_name)
            if project is None:
                fail(f"no project named {project_name!r}")
        rows = [{"id": str(t.id), "project": t.project.name, "label": t.label,
                 "scope": t.scope, "created": _when(t.created),
                 "expires_at": _when(t.expires_at) if t.expires_at else None,
                 "last_used_at": _when(t.last_used_at) if t.last_used_at else None,
                 "revoked": t.revoked, "state": auth.token_state(t)}
                for t in auth.list_tokens(session=session, project=project)]
    if json:
        print_json(rows)
        return
    columns = ("id", "project", "label", "scope", "created", "expires_at", "last_used_at",
               "state")
    titles = ("ID", "PROJECT", "LABEL", "SCOPE", "CREATED", "EXPIRES", "LAST USED", "STATE")
    cells = [titles] + [tuple(str(r[c] if r[c] is not None else "-") for c in columns)
                        for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(columns))]
    for row in cells:
        typer.echo("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip())


@admin_app.command("revoke-token")
def revoke_token(
    token_id: Annotated[str, typer.Argument(help="the token's id (hypodyn admin list-tokens)")],
) -> None:
    """Revoke a token: its next request is refused (401)."""
    import uuid

    from service import auth
    from service.db.migrations import upgrade_database
    from service.db.models import Token
    from service.db.session import write_session
    from service.settings import Settings

    try:
        tid = uuid.UUID(token_id)
    except ValueError:
        fail(f"{token_id!r} is not a token id (a UUID, as hypodyn admin list-tokens shows)")
    settings = Settings()
    upgrade_database(settings)
    with write_session(settings) as session:
        row = session.get(Token, tid)
        if row is None:
            fail(f"no token {tid}")
        was = row.revoked
        auth.revoke_token(session=session, token_id=tid)
        project = row.project.name
    verb = "was already revoked" if was else "revoked"
    err_console.print(f"token {tid} of project {project!r} {verb}", highlight=False)


@admin_app.command("prune")
def prune(
    older_than: Annotated[float, typer.Option(
        "--older-than", min=0.0, help="days since a cancelled study ended (or, if it never "
                                      "started, since it was created)")],
    keys_older_than: Annotated[float | None, typer.Option(
        "--keys-older-than", min=0.0, help="also delete Idempotency-Key records older than "
                                           "this many days (a retry with such a key is then "
                                           "a new request)")] = None,
    dry_run: Annotated[bool, typer.Option(
        "--dry-run", help="print what would be removed and remove nothing")] = False,
    json: JsonOpt = False,
) -> None:
    """Delete the data of cancelled studies older than --older-than days (runs, results, tooth
    histories, durability analyses), every array blob nothing references and, with
    --keys-older-than, old Idempotency-Key records; prints what it removed (or, with
    --dry-run, would remove)."""
    from service import retention
    from service.db.migrations import upgrade_database
    from service.db.session import write_session
    from service.settings import Settings

    for name, days in (("--older-than", older_than), ("--keys-older-than", keys_older_than)):
        if days is not None and not math.isfinite(days):
            fail(f"{name} must be a finite number of days, not {days}")
    settings = Settings()
    upgrade_database(settings)
    now = datetime.now(UTC)
    keys_before = None if keys_older_than is None else now - timedelta(days=keys_older_than)
    with write_session(settings) as session:
        studies, removed = retention.prune(session, now - timedelta(days=older_than),
                                           keys_before=keys_before, dry_run=dry_run)
        listed = [{"id": str(s.id), "name": s.name, "ended": _when(s.finished or s.created)}
                  for s in studies]
    if json:
        print_json({"dry_run": dry_run, "older_than_days": older_than, "studies": listed,
                    "removed": dict(sorted(removed.items()))})
        return
    verb = "would remove" if dry_run else "removed"
    for s in listed:
        typer.echo(f"{verb} cancelled study {s['id']} ({s['name'] or 'unnamed'}, ended "
                   f"{s['ended']})")
    rows = ", ".join(f"{n} {table}" for table, n in sorted(removed.items()) if n) or "nothing"
    typer.echo(f"{verb}: {rows}")


# --------------------------------------------------------------------------------------------
# Client commands
# --------------------------------------------------------------------------------------------


@contextmanager
def _client(server: str, token: str) -> Iterator[HypodynClient]:
    """A client (retrying transient failures) whose errors become one line naming the
    server's reason and a non-zero exit (:func:`service.cli.common.client_errors`)."""
    import httpx

    from service.client import HypodynClient

    with client_errors():
        try:
            with HypodynClient(server, token) as client:
                yield client
        except httpx.HTTPError as exc:  # anything the client did not classify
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
        rows = client.results(study_id, filters, extra=out is not None)  # a file: every column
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
    with _client(server, token) as client:
        analysis = client.durability(target_id, body, timeout=timeout)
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
