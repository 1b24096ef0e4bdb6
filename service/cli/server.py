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
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import typer

from service.cli.common import (
    client_errors,
    console,
    err_console,
    fail,
    load_study_file,
    print_json,
    read_text,
)

if TYPE_CHECKING:  # the client (httpx) is imported by the commands that use it
    from service.client import HypodynClient
    from service.settings import Settings
    from solver.vocabulary import LtcaFileFormat

admin_app = typer.Typer(help="Projects and their API tokens (acts on the database directly).",
                        no_args_is_help=True)

ServerOpt = Annotated[str, typer.Option("--server", envvar="HYPODYN_SERVER",
                                        help="server URL, e.g. http://127.0.0.1:8000")]
TokenOpt = Annotated[str, typer.Option("--token", envvar="HYPODYN_TOKEN",
                                       help="the project's API token")]
JsonOpt = Annotated[bool, typer.Option("--json", help="print JSON on stdout")]
#: Log levels of uvicorn (``hypodyn serve --log-level``).
LogLevel = Literal["critical", "error", "warning", "info", "debug", "trace"]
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


def data_settings(*, create: bool = False) -> Settings:
    """The settings in force (``HYPODYN_*``), after one stderr line naming the data folder and
    database they use. An embedded (SQLite) database whose folder does not exist is refused
    (exit 2) unless ``create``: a command run from another folder must not quietly start an
    empty database there (whose tokens the server never sees)."""
    from sqlalchemy.engine import make_url

    from service.settings import Settings

    settings = Settings()
    url = make_url(settings.database)
    if url.get_backend_name() != "sqlite" or url.database in (None, "", ":memory:"):
        err_console.print(f"hypodyn: database {url.render_as_string(hide_password=True)}",
                          highlight=False)
        return settings
    folder = (settings.data_dir if settings.database_url is None
              else Path(str(url.database)).parent).resolve()
    if not folder.is_dir():
        if not create:
            fail(f"no hypodyn data folder at {folder} (set HYPODYN_DATA_DIR to the folder "
                 "`hypodyn admin create-project` made, or run from the folder that holds "
                 f"{settings.data_dir}; `hypodyn admin create-project NAME` or `hypodyn serve "
                 "--create` starts a new one)")
        folder.mkdir(parents=True)
        err_console.print(f"hypodyn: created data folder {folder}", highlight=False)
    err_console.print(f"hypodyn: data folder {folder}, database {url.database}",
                      highlight=False)
    return settings


def serve(
    host: Annotated[str, typer.Option("--host", help="interface to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", help="TCP port")] = 8000,
    log_level: Annotated[LogLevel, typer.Option("--log-level", help="uvicorn log level")] = (
        "info"),
    workers: Annotated[int, typer.Option(
        "--workers", min=1, help="server processes; more than 1 only in distributed mode "
                                 "(PostgreSQL and a broker): embedded, one process owns the "
                                 "worker pool")] = 1,
    create: Annotated[bool, typer.Option(
        "--create", help="start a new embedded data folder if HYPODYN_DATA_DIR (default "
                         "./hypodyn-data) does not exist")] = False,
) -> None:
    """Run the API server, and in embedded mode the in-process worker pool.

    Settings come from HYPODYN_* variables (no broker: embedded). The database is migrated to
    the current schema first. With ``--workers N`` (distributed mode only) N processes share
    the port, each sending work through its own Celery producer."""
    settings = data_settings(create=create)  # first: a wrong folder fails at once

    import uvicorn

    from service.api.app import create_app
    from service.db.migrations import upgrade_database
    from service.runtime import RuntimeUnavailable, load_runtime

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

    settings = data_settings(create=True)  # the first command of a new setup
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

    expires_at = _expiry(expires_in) if expires_in is not None else None
    settings = data_settings()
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

    settings = data_settings()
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

    try:
        tid = uuid.UUID(token_id)
    except ValueError:
        fail(f"{token_id!r} is not a token id (a UUID, as hypodyn admin list-tokens shows)")
    settings = data_settings()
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

    for name, days in (("--older-than", older_than), ("--keys-older-than", keys_older_than)):
        if days is not None and not math.isfinite(days):
            fail(f"{name} must be a finite number of days, not {days}")
    settings = data_settings()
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
def client_session(server: str, token: str) -> Iterator[HypodynClient]:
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


def _set_patch(sets: list[str], parent_spec: dict[str, Any]) -> list[dict[str, Any]]:
    """The RFC 6902 patch of ``--set PATH=VALUE`` options on the parent's spec: the space
    parameter PATH's values become VALUE (a JSON list as given, a number as a one-value
    list); a PATH not in the space is added to it. In a ``list`` space (runs pair the i-th
    values) a single value is repeated for every run."""
    space = parent_spec.get("space") or {}
    present = space.get("parameters") or {}
    values: dict[str, Any] = {}
    for option in sets:
        path, sep, text = option.partition("=")
        path = path.strip()
        if not sep or not path:
            fail(f"--set {option!r}: give PATH=VALUE, e.g. --set backlash=1.2e-4")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            fail(f"--set {path}: {text!r} is neither a number nor a JSON list")
        if isinstance(value, bool) or not isinstance(value, int | float | list):
            fail(f"--set {path}: {text!r} is neither a number nor a JSON list")
        values[path] = value if isinstance(value, list) else [value]
    if space.get("kind", "list") == "list":
        merged = {**present, **values}
        runs = max((len(v) for v in merged.values() if isinstance(v, list)), default=1)
        values.update({path: v * runs for path, v in merged.items()
                       if isinstance(v, list) and len(v) == 1 and runs > 1})
    return [{"op": "replace" if path in present else "add",
             "path": "/space/parameters/" + path.replace("~", "~0").replace("/", "~1"),
             "value": value} for path, value in values.items()]


def submit(
    server: ServerOpt,
    token: TokenOpt,
    study_file: Annotated[Path | None, typer.Argument(
        help="study file (JSON): design, spec, ltca (not with --from)")] = None,
    from_study: Annotated[str | None, typer.Option(
        "--from", help="derive from this study: its spec, changed by --set", metavar="STUDY_ID",
        show_default=False)] = None,
    sets: Annotated[list[str] | None, typer.Option(
        "--set", help="with --from: PATH=VALUE sets space parameter PATH's values (a JSON list, "
                      "or a number for one value, repeated for every run of a list space; "
                      "a new PATH is added). Repeatable",
        metavar="PATH=VALUE", show_default=False)] = None,
    name: Annotated[str | None, typer.Option(
        "--name", help="with --from: the new study's name (default: the parent's)")] = None,
    idempotency_key: Annotated[str | None, typer.Option(
        "--idempotency-key", help="retry-safe: the same key returns the same study")] = None,
    wait: Annotated[bool, typer.Option(
        "--wait", help="after the id, show progress on stderr until the study ends; exit 1 "
                       "unless it completed")] = False,
    timeout: Annotated[float, typer.Option("--timeout", help="--wait limit, s")] = 3600.0,
    json: JsonOpt = False,
) -> None:
    """Submit a study file, or derive one from a study (--from, --set); prints the study id
    at once.

    With --json, prints the study instead (with --wait, the final one). Paths in the study
    file are relative to the study file's folder. A derived study records its parent and
    reuses the results of its runs whose inputs are unchanged."""
    if (study_file is None) == (from_study is None):
        fail("give a study file or --from STUDY_ID (not both)")
    if from_study is None and (sets or name is not None):
        fail("--set and --name go with --from STUDY_ID")
    if from_study is not None:
        with client_session(server, token) as client:
            patch = _set_patch(sets or [], client.study(from_study)["spec"])
            study = client.derive(from_study, patch, name=name, idempotency_key=idempotency_key)
            _submitted(client, study, wait, timeout, json)
        return
    assert study_file is not None
    doc = load_study_file(study_file)
    if doc.design is None and doc.design_id is None:
        fail(f"{study_file}: a bare study spec has no design; give the study file "
             "'design' (a path or an object) or 'design_id', and the spec under 'spec'")
    spec = dict(doc.spec)
    with client_session(server, token) as client:
        design_id = (client.create_design(doc.design)["id"] if doc.design is not None
                     else doc.design_id)
        assert design_id is not None
        if doc.ltca is not None:
            fmt: LtcaFileFormat = "json" if doc.ltca.suffix.lower() == ".json" else "csv"
            dataset = client.upload_ltca(design_id, doc.ltca_bytes, fmt=fmt)
            mesh = spec.get("mesh")
            spec["mesh"] = {**(mesh if isinstance(mesh, dict) else {}), "kind": "ltca",
                            "ltca_dataset_id": dataset["id"]}
        study = client.submit_study(design_id, spec, idempotency_key=idempotency_key)
        _submitted(client, study, wait, timeout, json)


def _submitted(client: HypodynClient, study: dict[str, Any], wait: bool, timeout: float,
               as_json: bool) -> None:
    """Print a submitted study's id (or, ``as_json``, the study) and with ``wait`` follow it
    to its end (exit 1 unless it completed)."""
    from service.lifecycle import StudyState

    if not as_json:  # the id first, so `STUDY=$(hypodyn submit f.json --wait)` holds only it
        typer.echo(study["id"])
        sys.stdout.flush()
    if wait:
        study = _follow(client, study["id"], timeout)
        if as_json:
            print_json(study)
        if study["state"] != StudyState.completed:
            _report_failure(client, study)
            raise typer.Exit(1)
    elif as_json:
        print_json(study)


#: Most failed runs listed when a waited-for study did not complete.
FAILED_RUNS_SHOWN = 10


def _follow(client: HypodynClient, study_id: str, timeout: float) -> dict[str, Any]:
    """Poll the study until it ends, with progress bars of runs and points on stderr; the
    final study (``TimeoutError`` past ``timeout`` s)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from service.lifecycle import LIVE_RUN_STATES

    def show(study: dict[str, Any]) -> None:
        p = study["progress"]
        bar.update(runs, total=study["n_runs"],
                   completed=study["n_runs"] - sum(p[s] for s in LIVE_RUN_STATES))
        bar.update(points, total=p["points_total"], completed=p["points_done"])

    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=err_console) as bar:
        runs = bar.add_task("runs", total=None)
        points = bar.add_task("points", total=None)
        return client.wait(study_id, timeout=timeout, poll=0.5, max_poll=2.0, on_update=show)


def _report_failure(client: HypodynClient, study: dict[str, Any]) -> None:
    """One stderr line for the study's end, one per failed run (index, state, error)."""
    p = study["progress"]
    err_console.print(f"study {study['id']} {study['state']}: {p['succeeded']} of "
                      f"{study['n_runs']} runs succeeded", highlight=False)
    failed = [r for r in client.runs(study["id"]) if r["state"] in ("failed", "failed_resource")]
    for run in failed[:FAILED_RUNS_SHOWN]:
        err_console.print(f"  run {run['index']} {run['state']}: "
                          f"{(run.get('error') or 'no error recorded').splitlines()[0]}",
                          highlight=False)
    if len(failed) > FAILED_RUNS_SHOWN:
        err_console.print(f"  … and {len(failed) - FAILED_RUNS_SHOWN} more failed runs",
                          highlight=False)


def status(study_id: Annotated[str, typer.Argument(help="study id")], server: ServerOpt,
           token: TokenOpt, json: JsonOpt = False) -> None:
    """A study's state and the count of its runs in each state."""
    from rich.table import Table

    from service.lifecycle import RunState

    with client_session(server, token) as client:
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
    if study.get("parent_id"):
        console.print(f"derived from study {study['parent_id']}")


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
    with client_session(server, token) as client:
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
    with client_session(server, token) as client:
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
