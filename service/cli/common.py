"""Shared pieces of the command line: reading inputs, choosing the mesh source, printing."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import typer
from rich.console import Console, ConsoleDimensions

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from solver.design import Design
    from solver.ltca.data import LtcaData
    from solver.mesh_source import ResolvedMesh
    from solver.vocabulary import MeshModel, StiffnessDefinition, UnloadedTe


#: Width of stdout when it is not a terminal (a pipe, a file): wide enough that no table is
#: wrapped or folded (a piped ``succeeded`` stays one word), as a script reading it expects.
PIPE_WIDTH = 10_000


class _Console(Console):
    """A rich console that is :data:`PIPE_WIDTH` wide when its output is not a terminal (rich's
    own fallback is 80 columns, or ``COLUMNS``, which wraps tables); a terminal keeps its own
    width."""

    @property
    def size(self) -> ConsoleDimensions:
        size = super().size
        if not self.is_terminal:
            return ConsoleDimensions(PIPE_WIDTH, size.height)
        return size

    @size.setter
    def size(self, new_size: tuple[int, int]) -> None:
        self._width, self._height = new_size


console = _Console()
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
    text = read_text(path, "design")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        fail(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")
    if not isinstance(data, dict):
        fail(f"{path}: a design must be a JSON object")
    return parse_design_or_fail(data, str(path))


def parse_design_or_fail(data: dict[str, Any], where: str) -> Design:
    """Validate a design's JSON object; exit 2 naming ``where`` and every invalid field."""
    from solver.design import parse_design
    from solver.errors import SolverInputError

    try:
        return parse_design(data)
    except SolverInputError as exc:
        fail(f"{where}: {exc}")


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


# --------------------------------------------------------------------------------------------
# Study files
# --------------------------------------------------------------------------------------------

#: The keys of a study file.
STUDY_FILE_KEYS = ("design", "design_id", "spec", "ltca")


@dataclass(frozen=True)
class StudyFile:
    """A study file read and checked: ``{"design": <object or path>, "spec": <StudySpec>}``
    (or ``"design_id"`` of a stored design instead of ``"design"``; an optional ``"ltca"``
    path), or, the older form ``hypodyn study run`` took, the bare spec.

    Paths inside are relative to the study file's own folder, whatever the working folder:
    ``design`` is the design's JSON object (read from its file), ``ltca`` the resolved path
    of a file that exists and can be read.
    """

    path: Path
    spec: dict[str, Any]
    design: dict[str, Any] | None = None
    design_id: str | None = None
    ltca: Path | None = None
    ltca_bytes: bytes = b""


def _json_object(text: str, where: str, what: str) -> dict[str, Any]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        fail(f"{where}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")
    if not isinstance(data, dict):
        fail(f"{where}: {what} must be a JSON object, not {type(data).__name__}")
    return data


def _referenced(study: Path, key: str, value: Any) -> Path:
    """The file ``value`` names, relative to the study file's folder; exit 2 naming the key
    and the resolved path when it is not a readable file."""
    if not isinstance(value, str) or not value.strip():
        fail(f"{study}: {key!r} must be a path (relative to the study file) or an object")
    target = Path(value) if Path(value).is_absolute() else study.parent / value
    if not target.is_file():
        reason = "is not a file" if target.exists() else "does not exist"
        fail(f"{study}: {key} {value!r} {reason} (looked for {target.resolve()}; paths in a "
             "study file are relative to the study file's folder)")
    return target


def load_study_file(path: Path) -> StudyFile:
    """Read a study file (:class:`StudyFile`); every problem, in the file or in a file it
    names, is one ``error:`` line and exit 2."""
    doc = _json_object(read_text(path, "study file"), str(path), "a study file")
    if "spec" not in doc and {"mesh", "analysis"} & set(doc):  # the bare spec, as of old
        return StudyFile(path=path, spec=doc)
    if "spec" not in doc or ("design" in doc) == ("design_id" in doc):
        fail(f"{path}: a study file is an object with 'spec' and one of 'design', 'design_id'"
             " (or a bare study spec with 'mesh' and 'analysis')")
    unknown = sorted(set(doc) - set(STUDY_FILE_KEYS))
    if unknown:
        fail(f"{path}: unknown keys {unknown}; allowed: {', '.join(STUDY_FILE_KEYS)}")
    if not isinstance(doc["spec"], dict):
        fail(f"{path}: 'spec' must be a JSON object")
    design: dict[str, Any] | None = None
    if "design" in doc:
        if isinstance(doc["design"], dict):
            design = doc["design"]
        else:
            file = _referenced(path, "design", doc["design"])
            design = _json_object(read_text(file, "design"), f"{path}: design {file}",
                                  "a design")
    elif not isinstance(doc["design_id"], str):
        fail(f"{path}: 'design_id' must be a design's id (a string)")
    ltca, content = None, b""
    if "ltca" in doc:
        ltca = _referenced(path, "ltca", doc["ltca"])
        try:
            content = ltca.read_bytes()
        except OSError as exc:
            fail(f"{path}: cannot read LTCA file {str(ltca)!r}: {exc.strerror}")
    return StudyFile(path=path, spec=doc["spec"], design=design, design_id=doc.get("design_id"),
                     ltca=ltca, ltca_bytes=content)
