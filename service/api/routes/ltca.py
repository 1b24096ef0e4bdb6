"""LTCA datasets: uploads in the neutral format, validated against their design, and the mesh
parameters synthesized from them."""

from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response, status
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from service import repository, retention
from service.api import idempotent
from service.api.deps import CurrentProject, Limit, Offset, SessionDep, SettingsDep
from service.api.errors import deleted, not_found, problem, too_large, unprocessable
from service.api.idempotent import IdempotencyKey
from service.db.models import LtcaDataset
from service.db.session import write_session
from service.idempotency import Replay
from service.repository import mesh_parameters_body as mesh_body
from service.schemas.common import Message, Page, QueryName, QueryNote, QueryNumber, QueryVersion
from service.schemas.examples import (
    LTCA_NOTES_EXAMPLES,
    LTCA_SOURCE_TOOL_EXAMPLES,
    LTCA_SOURCE_VERSION_EXAMPLES,
)
from service.schemas.ltca import LtcaDatasetRead, MeshParametersRead
from solver.design import parse_design
from solver.errors import LtcaFormatError, SolverInputError
from solver.ltca.data import LtcaData
from solver.ltca.format import loads, loads_csv, loads_json
from solver.mesh_source import load_case_torque, resolve_mesh, run_torque
from solver.synthesis import SynthesisOptions
from solver.vocabulary import Flank, LtcaFileFormat, MeshModel, StiffnessDefinition, UnloadedTe

router = APIRouter(tags=["ltca"])

#: The 409 of a DELETE, documented.
IN_USE = "a queued or running study uses the dataset (the detail says which)"

#: Raw-body media types and the format they announce.
MEDIA_FORMATS: dict[str, LtcaFileFormat] = {
    "text/csv": "csv", "application/json": "json"}
_UPLOAD_BODY = {
    "required": True,
    "description": "an LTCA file in the neutral format hypodyn-ltca 1, as the raw body or as "
                   "the multipart field `file` (`hypodyn ltca synth DESIGN.json --out "
                   "ltca.csv` writes one from the built-in LTCA)",
    "content": {
        "text/csv": {"schema": {"type": "string"}},
        "application/json": {"schema": {"type": "object"}},
        "multipart/form-data": {"schema": {
            "type": "object", "required": ["file"],
            "properties": {"file": {"type": "string", "format": "binary"}}}},
    },
}


@dataclass(frozen=True)
class Upload:
    raw: bytes
    #: csv or json where the media type (or file name) says so; None: sniff the content.
    hint: LtcaFileFormat | None


async def read_upload(request: Request, settings: SettingsDep) -> Upload:
    """The uploaded file, from a raw body or a multipart ``file`` field, at most
    ``settings.max_upload_bytes`` (the stream itself is cut off by BodyLimitMiddleware)."""
    media = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media == "multipart/form-data":
        try:
            form = await request.form(max_files=1, max_fields=0)
        except StarletteHTTPException as exc:  # Starlette's 400: malformed or overfull form
            if exc.status_code != status.HTTP_400_BAD_REQUEST:
                raise
            raise unprocessable([problem("body", f"multipart upload: {exc.detail}")]) from None
        file = form.get("file")
        if not isinstance(file, UploadFile):
            raise unprocessable([problem("file", "multipart upload needs a file field 'file'")])
        raw = await file.read()
        name = (file.filename or "").lower()
        part_media = (file.content_type or "").split(";")[0].strip().lower()
        hint = MEDIA_FORMATS.get(part_media) or (
            "csv" if name.endswith(".csv") else "json" if name.endswith(".json") else None)
    elif media in MEDIA_FORMATS:
        raw = await request.body()
        hint = MEDIA_FORMATS[media]
    else:
        raise HTTPException(status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                            detail=f"unsupported Content-Type {media or '(none)'!r}: send "
                                   "text/csv, application/json or multipart/form-data")
    if len(raw) > settings.max_upload_bytes:
        raise too_large(settings.max_upload_bytes)
    return Upload(raw, hint)


def _parse(upload: Upload, design_body: dict[str, Any]) -> tuple[LtcaData, LtcaFileFormat]:
    """Decode and validate against the design; 422 listing every problem with its location."""
    try:
        text = upload.raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise unprocessable([problem("body", f"not UTF-8 text: byte {exc.start} is invalid")]
                            ) from None
    fmt = upload.hint or ("json" if text.removeprefix("\ufeff").lstrip().startswith("{")
                          else "csv")
    reader = {"csv": loads_csv, "json": loads_json}[fmt] if upload.hint else loads
    try:
        return reader(text, parse_design(design_body)), fmt
    except LtcaFormatError as exc:
        raise unprocessable(problem(p.location, p.message) for p in exc.problems) from None


def _dataset_or_404(session: SessionDep, project: CurrentProject, dataset_id: uuid.UUID
                    ) -> LtcaDataset:
    row = repository.get_ltca_dataset(session=session, project_id=project.id,
                                      dataset_id=dataset_id)
    if row is None:
        raise not_found("LTCA dataset")
    return row


@router.post(
    "/designs/{design_id}/ltca",
    status_code=status.HTTP_201_CREATED,
    summary="Upload an LTCA file for a design (CSV or JSON, neutral format)",
    openapi_extra={"requestBody": _UPLOAD_BODY},
    responses={**idempotent.responses(LtcaDatasetRead, "these bytes existed already"),
               413: {"description": "larger than the upload limit"},
               415: {"description": "not CSV, JSON or multipart"}},
)
def upload_ltca(
    design_id: uuid.UUID,
    request: Request,
    session: SessionDep,
    project: CurrentProject,
    upload: Annotated[Upload, Depends(read_upload)],
    response: Response,
    source_tool: Annotated[QueryName | None, Query(
        max_length=200, description="program that produced the data (default: the file's)",
        openapi_examples=LTCA_SOURCE_TOOL_EXAMPLES)
    ] = None,
    source_version: Annotated[QueryVersion | None, Query(
        max_length=100, description="its version (default: the file's)",
        openapi_examples=LTCA_SOURCE_VERSION_EXAMPLES)] = None,
    notes: Annotated[QueryNote | None, Query(
        max_length=10_000, description="provenance notes (default: the file's)",
        openapi_examples=LTCA_NOTES_EXAMPLES)] = None,
    idempotency_key: IdempotencyKey = None,
) -> LtcaDatasetRead:
    """Validate the file against the design (tooth counts, roll grid, normals, positions, …)
    and store it with its provenance. The same bytes uploaded again for the same design answer
    200 with the first upload."""
    claimed = idempotent.begin(session, request, project, idempotency_key, {
        "sha256": hashlib.sha256(upload.raw).hexdigest(), "format": upload.hint})
    if isinstance(claimed, Replay):
        return LtcaDatasetRead.model_validate(idempotent.replayed(claimed, response))
    design = repository.get_design(session=session, project_id=project.id, design_id=design_id)
    if design is None:
        raise not_found("design")
    data, fmt = _parse(upload, design.body)
    row, created = repository.get_or_create_ltca_dataset(
        session=session, design=design, raw=upload.raw, data=data, file_format=fmt,
        source_tool=data.source.tool if source_tool is None else source_tool,
        source_version=data.source.version if source_version is None else source_version,
        notes=data.source.notes if notes is None else notes)
    answer = LtcaDatasetRead.model_validate(row)
    code = status.HTTP_201_CREATED if created else status.HTTP_200_OK
    idempotent.record(claimed, code, answer)
    session.commit()
    response.status_code = code
    return answer


@router.get("/designs/{design_id}/ltca", summary="List a design's LTCA datasets, newest first")
def list_ltca(design_id: uuid.UUID, session: SessionDep, project: CurrentProject,
              limit: Limit = 100, offset: Offset = 0) -> Page[LtcaDatasetRead]:
    design = repository.get_design(session=session, project_id=project.id, design_id=design_id)
    if design is None:
        raise not_found("design")
    rows, count = repository.list_ltca_datasets(session=session, design=design, limit=limit,
                                                offset=offset)
    return Page[LtcaDatasetRead](data=[LtcaDatasetRead.model_validate(r) for r in rows],
                                 count=count)


@router.get("/ltca/{dataset_id}", summary="Get an LTCA dataset (provenance and summary)")
def get_ltca(dataset_id: uuid.UUID, session: SessionDep, project: CurrentProject
             ) -> LtcaDatasetRead:
    return LtcaDatasetRead.model_validate(_dataset_or_404(session, project, dataset_id))


@router.delete("/ltca/{dataset_id}", status_code=status.HTTP_204_NO_CONTENT,
               response_class=Response, summary="Delete an LTCA dataset",
               responses={409: {"model": Message, "description": IN_USE}})
def delete_ltca(dataset_id: uuid.UUID, session: SessionDep, project: CurrentProject
                ) -> Response:
    """The dataset, the mesh parameters synthesized from it and its stored file go in one
    transaction. Refused (409) while a queued or running study computes with it; finished
    studies keep their results."""
    dataset = _dataset_or_404(session, project, dataset_id)
    return deleted(session, lambda: retention.delete_ltca_dataset(session, dataset))


@router.get(
    "/ltca/{dataset_id}/mesh",
    summary="Mesh parameters synthesized from a dataset's load case",
    responses={422: {"description": "no such load case, or options the data cannot satisfy"}},
)
def get_mesh(
    dataset_id: uuid.UUID,
    session: SessionDep,
    settings: SettingsDep,
    project: CurrentProject,
    model: Annotated[MeshModel, Query(description="single- or multi-point mesh")] = "multi",
    torque: Annotated[QueryNumber | None, Query(
        description="pinion torque of the load case, N·m (finite); needed when the data hold "
                    "several")
    ] = None,
    unloaded_te: Annotated[UnloadedTe, Query(
        description="per-pair or common unloaded TE")] = "per_pair",
    stiffness: Annotated[StiffnessDefinition, Query(
        description="secant or incremental mesh stiffness")] = "secant",
    flank: Annotated[Flank, Query(description="flank")] = "drive",
) -> MeshParametersRead:
    """Per-interface time-averaged parameters and per-roll-angle arrays: the mesh a run at
    pinion torque ``torque`` (default the design's operating torque) synthesizes from this
    dataset (:mod:`solver.mesh_source`: data with one load case give that load case). The
    result is cached per (dataset, model, load case, options); a miss is computed in the
    request (milliseconds)."""
    dataset = _dataset_or_404(session, project, dataset_id)
    options = SynthesisOptions(unloaded_te=unloaded_te, stiffness=stiffness, flank=flank)
    options_hash = repository.synthesis_options_hash(options)
    row = repository.get_design(session=session, project_id=project.id,
                                design_id=dataset.design_id)
    assert row is not None  # same project, and designs cascade to their datasets
    design = parse_design(row.body)
    case = load_case_torque(dataset.summary["torques"], run_torque(design, torque))
    cached = repository.get_mesh_parameters(
        session=session, dataset_id=dataset.id, model=model, pinion_torque=case,
        options_hash=options_hash)
    if cached is not None:
        return MeshParametersRead.model_validate({"dataset_id": dataset.id, **cached.body})
    data = loads(repository.ltca_text(session=session, dataset=dataset), design)
    try:
        mesh = resolve_mesh(design, "ltca", ltca=data, model=model, torque=torque,
                            options=options)
    except SolverInputError as exc:
        raise unprocessable([problem("query.torque" if "torque" in str(exc) else "query",
                                     str(exc))]) from None
    assert mesh.table is not None  # an LTCA mesh is synthesized
    table = mesh.table
    body = mesh_body(table)
    session.rollback()  # end the read transaction before writing the cache row
    with write_session(settings) as cache:
        repository.save_mesh_parameters(session=cache, dataset_id=dataset.id, model=model,
                                        pinion_torque=table.pinion_torque,
                                        options_hash=options_hash, body=body)
    return MeshParametersRead.model_validate({"dataset_id": dataset.id, **body})
