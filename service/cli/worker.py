"""``hypodyn worker`` (a Celery worker) and ``hypodyn study run`` (a study run locally)."""

from __future__ import annotations

import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from service.cli.common import (
    console,
    err_console,
    fail,
    load_design,
    load_study_file,
    parse_design_or_fail,
    print_json,
)

if TYPE_CHECKING:
    from service.db.models import Run
    from service.runtime import WorkerRuntime
    from service.settings import Settings
    from service.study_spec import StudySpec
    from solver.design import Design

study_app = typer.Typer(help="Parameter studies.", no_args_is_help=True)

#: Seconds between progress polls of ``hypodyn study run``.
POLL_S = 0.2
#: Project of studies run with ``hypodyn study run``.
LOCAL_PROJECT = "local"


def worker(
    queues: Annotated[str, typer.Option("--queues", "-Q", help="queues to consume")] = (
        "mesh,sweeps"),
    concurrency: Annotated[int | None, typer.Option(
        "--concurrency", "-c", help="pool processes (default: the CPU count)")] = None,
    loglevel: Annotated[str, typer.Option("--loglevel", "-l", help="log level")] = "INFO",
    hostname: Annotated[str | None, typer.Option(
        "--hostname", "-n", help="node name, e.g. sweeps1@%h (default: celery@<host>); give "
        "each worker on one host its own")] = None,
) -> None:
    """Start a Celery worker (HYPODYN_BROKER_URL, HYPODYN_DATABASE_URL from the environment).

    Run one worker per queue in production: ``-Q mesh`` for short work, ``-Q sweeps`` for
    sweep chunks. Each worker also runs the reaper of stale runs.
    """
    from service.outbox import QUEUES
    from service.settings import Settings

    if Settings().broker_url is None:
        fail("HYPODYN_BROKER_URL is not set: a worker needs a broker (redis://…); without one "
             "hypodyn runs studies in its embedded pool")
    names = [q.strip() for q in queues.split(",") if q.strip()]
    unknown = sorted(set(names) - set(QUEUES))
    if not names or unknown:
        fail(f"--queues: unknown queue(s) {', '.join(unknown) or '(none given)'}; "
             f"known: {', '.join(QUEUES)}")
    argv = ["worker", f"--queues={','.join(names)}", f"--loglevel={loglevel}"]
    if concurrency is not None:
        argv.append(f"--concurrency={concurrency}")
    if hostname is not None:
        argv.append(f"--hostname={hostname}")
    _runtime().run_celery_worker(argv)


def _runtime() -> WorkerRuntime:
    """The installed worker runtime (exit 2 with the reason if there is none)."""
    from service.runtime import RuntimeUnavailable, load_runtime

    try:
        return load_runtime()
    except RuntimeUnavailable as exc:
        fail(str(exc))


@contextmanager
def _data_dir(path: Path | None) -> Iterator[Path]:
    if path is not None:
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="hypodyn-study-") as tmp:
        yield Path(tmp)


def _result_rows(runs: list[Run], kind: str) -> list[dict[str, Any]]:
    rows = []
    for run in runs:
        row: dict[str, Any] = {"run": run.index, **run.parameters, "state": run.state,
                               "attempts": run.attempts,
                               "points": f"{run.points_done}/{run.points_total}"}
        s = run.summary or {}
        if kind == "nltv":
            row["max DTE rms (µm)"] = (None if s.get("max_dte_rms_m") is None
                                       else round(s["max_dte_rms_m"] * 1e6, 4))
            row["max K_v"] = s.get("max_dynamic_factor")
            row["regimes"] = ", ".join(f"{k} {v}" for k, v in s.get("regimes", {}).items())
        elif kind == "lti":
            row["peak DTE at (Hz)"] = s.get("peak_angular_dte_hz")
            row["peak force (N)"] = s.get("peak_net_force_n")
        else:
            f = [x for x in s.get("natural_frequencies_hz", []) if x > 0][:3]
            row["f1..f3 (Hz)"] = " ".join(f"{x:.1f}" for x in f)
        row["error"] = run.error[:80]
        rows.append(row)
    if not any(r["error"] for r in rows):
        for r in rows:
            del r["error"]
    return rows


def _print_table(rows: list[dict[str, Any]], title: str) -> None:
    from rich.table import Table

    table = Table(title=title)
    for col in rows[0]:
        table.add_column(str(col), justify="left" if col in ("state", "error") else "right",
                         overflow="fold")
    for row in rows:
        table.add_row(*("" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))
                        for v in row.values()))
    console.print(table)


def _submit(settings: Settings, design: Design, spec: StudySpec) -> uuid.UUID:
    """Add the study to project "local" of the embedded database and commit; its id."""
    from sqlalchemy import select

    from service import repository
    from service.db import models
    from service.db.session import write_session
    from service.studies import submit_study

    with write_session(settings) as session:
        project = session.scalars(select(models.Project).where(
            models.Project.name == LOCAL_PROJECT)).one_or_none()
        if project is None:
            project = models.Project(name=LOCAL_PROJECT)
            session.add(project)
            session.flush()
        row, _ = repository.get_or_create_design(session=session, project_id=project.id,
                                                 design=design)
        study = submit_study(session, project_id=project.id, design=row, spec=spec,
                             chunk_points=settings.sweep_chunk_points)
        return study.id


def _follow(settings: Settings, study_id: uuid.UUID) -> None:
    """Progress bars of runs and points until the study is terminal."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from service.db import models
    from service.db.session import session_factory
    from service.lifecycle import LIVE_RUN_STATES, TERMINAL_STUDY_STATES, study_progress

    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=err_console,
                  transient=True) as bar:
        runs_bar = bar.add_task("runs", total=None)
        points_bar = bar.add_task("points", total=None)
        while True:
            with session_factory(settings)() as session:
                study = session.get_one(models.Study, study_id)
                p = study_progress(session, study)
            bar.update(runs_bar, total=p["runs_total"],
                       completed=p["runs_total"] - sum(p[s] for s in LIVE_RUN_STATES))
            bar.update(points_bar, total=p["points_total"], completed=p["points_done"])
            if study.state in TERMINAL_STUDY_STATES:
                return
            time.sleep(POLL_S)


def run_local_study(spec: StudySpec, design: Design, data_dir: Path | None = None,
                    workers: int = 2) -> tuple[list[dict[str, Any]], str]:
    """Run ``spec`` on ``design`` in embedded mode (SQLite in ``data_dir`` or a temporary
    folder, the in-process pool) with progress bars; the result rows and the study state.

    Raises
    ------
    StudySpecError
        If the spec does not fit the design (nothing is written).
    """
    from service.db import models
    from service.db.migrations import upgrade_database
    from service.db.session import session_factory
    from service.settings import Settings

    runtime = _runtime()
    with _data_dir(data_dir) as folder:
        settings = Settings(data_dir=folder, database_url=None, broker_url=None,
                            embedded_workers=workers)
        upgrade_database(settings)
        study_id = _submit(settings, design, spec)
        runtime.attach(settings)
        try:
            _follow(settings, study_id)
        finally:
            runtime.detach()
        with session_factory(settings)() as session:
            study = session.get_one(models.Study, study_id)
            return _result_rows(list(study.runs), spec.analysis.kind), study.state


@study_app.command("run")
def run_study(
    study_file: Annotated[Path, typer.Argument(
        help="study file (JSON), as hypodyn submit takes: design (path or object) and spec")],
    design_file: Annotated[Path | None, typer.Option(
        "--design", help="design JSON file, for a study file without one (default: the "
                         "reference design)")] = None,
    data_dir: Annotated[Path | None, typer.Option(
        "--data-dir", help="keep the SQLite database here (default: a temporary folder)")] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="threads of the pool")] = 2,
    json: Annotated[bool, typer.Option("--json", help="print the result rows as JSON")] = False,
) -> None:
    """Run a study locally in embedded mode (SQLite, in-process pool): progress bars of runs
    and points, then the table of runs. Exit 1 if the study did not complete.

    The study file is the one ``hypodyn submit`` takes, ``{"design": <path or object>,
    "spec": {...}}`` (paths relative to the study file's folder); a bare spec (the older
    form) runs on --design or the reference design."""
    from pydantic import ValidationError

    from service.lifecycle import StudyState
    from service.study_spec import StudySpec, StudySpecError, spec_error_text
    from solver.reference import reference_design

    doc = load_study_file(study_file)
    if doc.design_id is not None:
        fail(f"{study_file}: 'design_id' names a design stored on a server; hypodyn study run "
             "needs the design itself ('design': a path or an object), or use hypodyn submit")
    if doc.ltca is not None:
        fail(f"{study_file}: 'ltca' uploads an LTCA file to a server; hypodyn study run uses "
             "the built-in LTCA or the design's constant mesh (or use hypodyn submit)")
    if doc.design is not None and design_file is not None:
        fail(f"{study_file} names its design; give --design only with a bare study spec")
    try:
        spec = StudySpec.model_validate(doc.spec)
    except ValidationError as exc:
        fail(f"{study_file}: invalid study:\n{spec_error_text(exc)}")
    if doc.design is not None:
        design = parse_design_or_fail(doc.design, f"{study_file}: design")
    elif design_file is not None:
        design = load_design(design_file)
    else:
        design = reference_design()
    try:
        rows, state = run_local_study(spec, design, data_dir, workers)
    except StudySpecError as exc:
        fail(f"{study_file}: {exc}")
    if json:
        print_json({"state": state, "runs": rows})
    else:
        _print_table(rows, f"study {spec.name or study_file.stem}: {state}")
        err_console.print(f"{len(rows)} runs, study {state}"
                          + ("" if data_dir else " (temporary database, removed)"))
    if state != StudyState.completed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add ``worker`` and ``study`` to the ``hypodyn`` command line."""
    app.command("worker")(worker)
    app.add_typer(study_app, name="study")
