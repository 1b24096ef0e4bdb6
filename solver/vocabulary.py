"""The words of the domain: every closed set of names the solver, the service and the API use.

Each vocabulary is a ``Literal`` type (for type checking and for pydantic, which turns it into
an ``enum`` in the API's OpenAPI document) and a tuple of its values in their canonical order
(for loops, validation messages and database checks). The tuple is always derived from the
type, so the two cannot drift apart. Lifecycle states (queued, running, …) are not here: they
belong to the state machines of ``service.lifecycle``.

Examples
--------
>>> FLANKS
('drive', 'coast')
>>> "hertz" in CONTACT_LAWS
True
"""

from __future__ import annotations

from typing import Literal, get_args

# --- gear pair ------------------------------------------------------------------------------

#: The two members of a gear pair.
Member = Literal["pinion", "gear"]
MEMBERS: tuple[Member, ...] = get_args(Member)
#: The loaded flank: drive (positive pinion torque) or coast.
Flank = Literal["drive", "coast"]
FLANKS: tuple[Flank, ...] = get_args(Flank)
#: Tooth failure modes of the durability rating: root bending and flank contact (pitting).
FailureMode = Literal["bending", "contact"]
FAILURE_MODES: tuple[FailureMode, ...] = get_args(FailureMode)

# --- LTCA and mesh synthesis ----------------------------------------------------------------

#: Files of the neutral LTCA format.
LtcaFileFormat = Literal["csv", "json"]
LTCA_FILE_FORMATS: tuple[LtcaFileFormat, ...] = get_args(LtcaFileFormat)
#: Cell force law of the built-in LTCA.
ContactLaw = Literal["linear", "hertz"]
CONTACT_LAWS: tuple[ContactLaw, ...] = get_args(ContactLaw)
#: One mesh interface for the whole mesh, or one per engaged tooth pair.
MeshModel = Literal["single", "multi"]
MESH_MODELS: tuple[MeshModel, ...] = get_args(MeshModel)
#: Unloaded transmission error of the multi-point mesh: each pair's own, or one for all.
UnloadedTe = Literal["per_pair", "common"]
UNLOADED_TE_CHOICES: tuple[UnloadedTe, ...] = get_args(UnloadedTe)
#: Mesh stiffness definition: secant F/(δ − e₀), or incremental dF/dδ between load cases.
StiffnessDefinition = Literal["secant", "incremental"]
STIFFNESS_CHOICES: tuple[StiffnessDefinition, ...] = get_args(StiffnessDefinition)
#: Which couple a single mesh force drops: keep both spin-axis moments, the central axis, or
#: the moment about the global origin.
Closure = Literal["torque", "centroid", "origin"]
CLOSURES: tuple[Closure, ...] = get_args(Closure)
#: Where a run's mesh comes from: an uploaded LTCA dataset, the built-in LTCA of the design,
#: or the design's constant single-point mesh.
MeshSourceKind = Literal["ltca", "builtin", "constant"]
MESH_SOURCE_KINDS: tuple[MeshSourceKind, ...] = get_args(MeshSourceKind)

# --- analyses -------------------------------------------------------------------------------

#: What a run computes: undamped modes, the linear frequency response, or nonlinear
#: time-varying steady states.
AnalysisKind = Literal["modes", "lti", "nltv"]
ANALYSIS_KINDS: tuple[AnalysisKind, ...] = get_args(AnalysisKind)
#: NLTV sweeps: every point from the static state, or each from its neighbour's orbit.
SweepMode = Literal["independent", "continuation"]
SWEEP_MODES: tuple[SweepMode, ...] = get_args(SweepMode)
#: Directions of a continuation sweep.
SweepDirection = Literal["up", "down", "both"]
SWEEP_DIRECTIONS: tuple[SweepDirection, ...] = get_args(SweepDirection)
#: The sweep a stored operating point belongs to: an independent NLTV sweep, one direction
#: of a continuation, or the LTI frequency response.
PointDirection = Literal["independent", "up", "down", "lti"]
POINT_DIRECTIONS: tuple[PointDirection, ...] = get_args(PointDirection)
#: How an NLTV point ended: a verified periodic orbit, a response that is not periodic, or
#: the cycle cap.
SteadyStatus = Literal["periodic", "non_periodic", "max_cycles"]
STEADY_STATUSES: tuple[SteadyStatus, ...] = get_args(SteadyStatus)
#: The status of a stored operating point: an NLTV status, or ``linear`` for an LTI point.
PointStatus = Literal["periodic", "non_periodic", "max_cycles", "linear"]
POINT_STATUSES: tuple[PointStatus, ...] = get_args(PointStatus)
#: Contact regime of a mesh or an interface over a steady state (physics: no separation,
#: separation without back-side contact, back-side impacts).
Regime = Literal["no_impact", "single_sided", "double_sided"]
REGIMES: tuple[Regime, ...] = get_args(Regime)

# --- results ------------------------------------------------------------------------------

#: File formats of exported result tables.
ExportFormat = Literal["parquet", "csv"]
EXPORT_FORMATS: tuple[ExportFormat, ...] = get_args(ExportFormat)

# --- durability -----------------------------------------------------------------------------

#: Miner rule below the S-N knee: original (no damage), elementary (slope continues),
#: Haibach (slope 2k − 1).
MinerVariant = Literal["original", "elementary", "haibach"]
MINER_VARIANTS: tuple[MinerVariant, ...] = get_args(MinerVariant)
#: Rainflow residue: half cycles, or closed as if the history repeated.
ResidueMode = Literal["half", "periodic"]
RESIDUE_MODES: tuple[ResidueMode, ...] = get_args(ResidueMode)
