"""Shared pieces of the command line: reading inputs, choosing the mesh source, printing."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import typer
from rich.console import Console

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from solver.design import Design
    from solver.ltca.data import LtcaData
    from solver.mesh_source import ResolvedMesh
    from solver.vocabulary import MeshModel, StiffnessDefinition, UnloadedTe


console = Console()
err_console = Console(stderr=True, soft_wrap=True)  # errors and logs are never re-wrapped


def fail(message: str, code: int = 2) -> NoReturn:
    """Print ``message`` to stderr and exit with ``code`` (2: bad input)."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False)
    raise typer.Exit(code)


@contextmanager
def client_errors() -> Iterator[None]:
    """Errors of :mod:`service.client` as one line on stderr, no traceback: exit 2 for a
    refused request (4xx: the request must change) or a bad client setting, 1 for a server
    error, a server that stayed unreachable through the client's retries, or a wait that timed
    out."""
    from service.client import ApiError, ClientConfigError

    try:
        yield
    except ApiError as exc:
        code = 2 if exc.status_code is not None and exc.status_code < 500 else 1
        fail(str(exc), code=code)
    except TimeoutError as exc:
        fail(str(exc), code=1)
    except ClientConfigError as exc:
        fail(str(exc))


def read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        fail(f"cannot read {what} {str(path)!r}: {exc.strerror}")


def load_design(path: Path) -> Design:
    """Read and validate a design JSON file; exit 2 naming every invalid field."""
    from solver.design import parse_design
    from solver.errors import SolverInputError

    text = read_text(path, "design")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        fail(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")
    if not isinstance(data, dict):
        fail(f"{path}: a design must be a JSON object")
    try:
        return parse_design(data)
    except SolverInputError as exc:
        fail(f"{path}: {exc}")


def load_ltca(path: Path, design: Design | None) -> LtcaData:
    """Read an LTCA file in the neutral format (CSV or JSON), validated against ``design``."""
    from solver.errors import SolverInputError
    from solver.ltca.format import loads

    try:
        return loads(read_text(path, "LTCA file"), design)
    except SolverInputError as exc:
        fail(f"{path}: {exc}")


def mesh_source(
    design: Design,
    ltca: Path | None,
    synthetic: bool,
    model: MeshModel,
    torque: float | None,
    unloaded_te: UnloadedTe = "per_pair",
    stiffness: StiffnessDefinition = "secant",
    allow_constant: bool = True,
) -> ResolvedMesh:
    """The mesh of ``--ltca FILE``, ``--synthetic`` (the built-in LTCA) or, without either,
    the design's constant mesh (:func:`solver.mesh_source.resolve_mesh`: the torque rule)."""
    from solver.errors import SolverInputError
    from solver.mesh_source import resolve_mesh
    from solver.synthesis import SynthesisOptions

    if ltca is not None and synthetic:
        fail("give either --ltca FILE or --synthetic, not both")
    options = SynthesisOptions(unloaded_te=unloaded_te, stiffness=stiffness)
    try:
        if ltca is not None:
            return resolve_mesh(design, "ltca", ltca=load_ltca(ltca, design), model=model,
                                torque=torque, options=options, ltca_name=ltca.name)
        if synthetic:
            return resolve_mesh(design, "builtin", model=model, torque=torque, options=options)
        if allow_constant and design.mesh_constant is not None:
            return resolve_mesh(design, "constant", torque=torque)
    except SolverInputError as exc:
        fail(str(exc))
    fail(
        "no mesh: give --ltca FILE or --synthetic"
        + ("" if not allow_constant else " (the design has no mesh_constant block)")
    )


def print_json(obj: Any) -> None:
    typer.echo(json.dumps(obj, indent=2, allow_nan=False))


def save_figure(fig: Figure, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    err_console.print(f"wrote {path}", highlight=False)
