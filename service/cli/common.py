"""Shared pieces of the command line: reading inputs, choosing the mesh source, printing."""

from __future__ import annotations

import json
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any, NoReturn

import typer
from matplotlib.figure import Figure
from rich.console import Console

from solver.design import Design, parse_design
from solver.errors import SolverInputError
from solver.ltca.builtin import generate_ltca
from solver.ltca.data import LtcaData
from solver.ltca.format import loads
from solver.mesh_params import MeanMesh, MeshTable, constant_mesh
from solver.synthesis import SynthesisOptions, synthesize

console = Console()
err_console = Console(stderr=True, soft_wrap=True)  # errors and logs are never re-wrapped


class MeshModel(StrEnum):
    single = "single"
    multi = "multi"


class UnloadedTe(StrEnum):
    per_pair = "per_pair"
    common = "common"


class StiffnessDefinition(StrEnum):
    secant = "secant"
    incremental = "incremental"


def fail(message: str, code: int = 2) -> NoReturn:
    """Print ``message`` to stderr and exit with ``code`` (2: bad input)."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False)
    raise typer.Exit(code)


def read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        fail(f"cannot read {what} {str(path)!r}: {exc.strerror}")


def load_design(path: Path) -> Design:
    """Read and validate a design JSON file; exit 2 naming every invalid field."""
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
    try:
        return loads(read_text(path, "LTCA file"), design)
    except SolverInputError as exc:
        fail(f"{path}: {exc}")


@dataclass(frozen=True)
class MeshSource:
    """Where the mesh parameters come from, and the synthesized table when there is one."""

    label: str
    mean: MeanMesh
    table: MeshTable | None


def torques_for(
    design: Design, torque: float | None, stiffness: StiffnessDefinition
) -> list[float]:
    """Load cases the built-in LTCA must produce: the torque, and one 10 % above it for the
    incremental stiffness."""
    t = design.operating.pinion_torque if torque is None else torque
    return [t, 1.1 * t] if stiffness is StiffnessDefinition.incremental else [t]


def mesh_source(
    design: Design,
    ltca: Path | None,
    synthetic: bool,
    model: MeshModel,
    torque: float | None,
    unloaded_te: UnloadedTe = UnloadedTe.per_pair,
    stiffness: StiffnessDefinition = StiffnessDefinition.secant,
    allow_constant: bool = True,
) -> MeshSource:
    """Resolve the mesh: an LTCA file, the built-in LTCA, or the design's constant mesh."""
    if ltca is not None and synthetic:
        fail("give either --ltca FILE or --synthetic, not both")
    options = SynthesisOptions(unloaded_te=unloaded_te.value, stiffness=stiffness.value)
    try:
        if ltca is not None:
            data = load_ltca(ltca, design)
            t = torque
            if t is None and len(data.load_cases) > 1:
                t = design.operating.pinion_torque
            table = synthesize(data, design, model=model.value, pinion_torque=t, options=options)
            return MeshSource(f"{model.value}-point from {ltca.name}", table.mean(), table)
        if synthetic:
            torques = torques_for(design, torque, stiffness)
            data = generate_ltca(design, torques)
            table = synthesize(
                data, design, model=model.value, pinion_torque=torques[0], options=options
            )
            return MeshSource(f"{model.value}-point, built-in LTCA", table.mean(), table)
    except SolverInputError as exc:
        fail(str(exc))
    if allow_constant and design.mesh_constant is not None:
        return MeshSource(
            "constant single-point (design mesh_constant)", constant_mesh(design), None
        )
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
