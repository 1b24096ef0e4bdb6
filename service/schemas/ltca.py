"""LTCA datasets and the mesh parameters synthesized from them."""

from __future__ import annotations

import uuid

from pydantic import Field

from service.schemas.common import MaybeFloat, OutputModel, Resource
from solver.vocabulary import LtcaFileFormat, MeshModel


class LtcaLoadCaseSummary(OutputModel):
    """One load case of an uploaded dataset."""

    pinion_torque: float = Field(description="pinion torque of the load case, N·m")
    roll_angles: int = Field(description="roll angles per mesh cycle")
    cells: int = Field(description="contact cells")
    pairs: int = Field(description="tooth pairs with cells")
    mean_pairs_in_contact: float = Field(description="pairs in contact, mean over roll angles")
    te_loaded_mean: float = Field(description="loaded angular TE, mean, rad (gear-referred)")
    te_loaded_peak_to_peak: float = Field(description="loaded angular TE, max − min, rad")


class LtcaSummary(OutputModel):
    """What a dataset holds."""

    torques: list[float] = Field(description="pinion torques of the load cases, N·m, ascending")
    n_roll: list[int] = Field(description="roll angles per mesh cycle, per load case")
    pairs: list[int] = Field(description="tooth-pair labels present in any load case")
    cells: int = Field(description="contact cells over all load cases")
    load_cases: list[LtcaLoadCaseSummary]


class LtcaDatasetRead(Resource):
    """An uploaded LTCA file in the neutral format, with its provenance."""

    design_id: uuid.UUID = Field(description="the design the data was validated against")
    content_hash: str = Field(description="SHA-256 (hex) of the uploaded bytes")
    file_format: LtcaFileFormat = Field(description="neutral-format flavour")
    source_tool: str = Field(description="program that produced the data")
    source_version: str = Field(description="version of that program")
    notes: str = Field(description="free-text provenance notes")
    size_bytes: int = Field(description="size of the upload, bytes")
    summary: LtcaSummary


class MeshInterfaceRow(OutputModel):
    """Time-averaged parameters of one mesh interface (``service.reports.mesh_rows``)."""

    pair: int = Field(description="tooth-pair label (0 for the single-point mesh)")
    contact_fraction: MaybeFloat = Field(description="fraction of the mesh cycle in contact")
    stiffness: MaybeFloat = Field(description="mean mesh stiffness, N/m")
    stiffness_max: MaybeFloat = Field(description="largest mesh stiffness over the cycle, N/m")
    force: MaybeFloat = Field(description="mean quasi-static force, N")
    lambda_pz: MaybeFloat = Field(description="mean pinion directional rotation radius λ_pz, m")
    lambda_gz: MaybeFloat = Field(description="mean gear directional rotation radius λ_gz, m")
    te_loaded: MaybeFloat = Field(description="mean translational loaded TE e_L, m")
    te_unloaded: MaybeFloat = Field(description="mean translational unloaded TE e_0, m")
    mesh_point: list[MaybeFloat] = Field(description="mean mesh point (x, y, z), m, global frame")
    line_of_action: list[MaybeFloat] = Field(description="mean line of action, unit vector")
    max_dropped_couple: MaybeFloat = Field(description="largest dropped-couple fraction ρ")


class MeshPerRoll(OutputModel):
    """Mesh parameters at each roll angle; n_roll roll angles, n_if interfaces."""

    roll_angles: list[float] = Field(description="pinion roll angles, rad, shape (n_roll,)")
    force: list[list[MaybeFloat]] = Field(description="|F_j|, N, shape (n_roll, n_if)")
    stiffness: list[list[MaybeFloat]] = Field(description="mesh stiffness, N/m, (n_roll, n_if)")
    te_loaded: list[list[MaybeFloat]] = Field(
        description="translational loaded TE, m, (n_roll, n_if)")
    te_unloaded: list[list[MaybeFloat]] = Field(
        description="translational unloaded TE, m, (n_roll, n_if)")
    in_contact: list[list[bool]] = Field(description="in contact, shape (n_roll, n_if)")
    mesh_point: list[list[list[MaybeFloat]]] = Field(
        description="mesh point, m, global frame, shape (n_roll, n_if, 3)")
    line_of_action: list[list[list[MaybeFloat]]] = Field(
        description="line of action (unit, zero where no force), shape (n_roll, n_if, 3)")
    dropped_couple: list[list[MaybeFloat]] = Field(description="ρ, shape (n_roll, n_if)")
    h_pinion: list[list[list[MaybeFloat]]] = Field(
        description="directional vectors [n; λ] in the pinion frame (m for λ), (n_roll, n_if, 6)")
    h_gear: list[list[list[MaybeFloat]]] = Field(
        description="directional vectors [n; λ] in the gear frame (m for λ), (n_roll, n_if, 6)")
    te_angular_loaded: list[MaybeFloat] = Field(
        description="loaded angular TE from the LTCA, rad (gear-referred), shape (n_roll,)")


class MeshParametersRead(OutputModel):
    """Mesh parameters synthesized from a dataset's load case (docs/formulation.md §2.1–2.3)."""

    dataset_id: uuid.UUID
    model: MeshModel = Field(description="single-point or multi-point mesh")
    pinion_torque: float = Field(description="pinion torque of the load case used, N·m")
    contact_ratio: MaybeFloat = Field(description="loaded contact ratio")
    options: dict[str, str | float] = Field(description="synthesis options used (provenance)")
    interfaces: list[MeshInterfaceRow]
    per_roll: MeshPerRoll
