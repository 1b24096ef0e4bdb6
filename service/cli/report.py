"""``hypodyn report STUDY_ID --out FILE.html``: a study's design-review report from a server
(``--server``/``--token`` or ``HYPODYN_SERVER``/``HYPODYN_TOKEN``, as ``hypodyn status``): one
self-contained HTML file, images inlined, that opens offline and can be attached to a review
(``GET /api/v1/studies/{id}/report.html``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from service.cli.common import err_console, fail
from service.cli.server import ServerOpt, TokenOpt, client_session


def report(
    study_id: Annotated[str, typer.Argument(help="study id")],
    server: ServerOpt,
    token: TokenOpt,
    out: Annotated[Path, typer.Option(
        "--out", help="HTML file to write (e.g. review.html); its folder is created")],
) -> None:
    """Write a study's self-contained HTML report: provenance, mesh parameters, sweep
    overlays with jumps, the runs and their figures of merit, K_v map and damage table."""
    if out.suffix.lower() not in (".html", ".htm"):
        fail(f"--out must end in .html, not {out.suffix or 'no suffix'!r}")
    if out.is_dir():
        fail(f"--out {str(out)!r} is a folder; give a file name ending in .html")
    with client_session(server, token) as client:
        content = client.report(study_id)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(content)
    except OSError as exc:
        fail(f"cannot write {str(out)!r}: {exc.strerror}", code=1)
    err_console.print(f"wrote {out} ({len(content) / 1e6:.2f} MB)", highlight=False)
