"""The gear-system design: a typed, validated description of a hypoid pair and its driveline.

SI units throughout: m, kg, kg·m², N/m, N·m/rad, N·m, rad. Angles in the blank geometry are in
degrees, and their field names say so (``*_deg``). Coordinates are in the design's global frame
(for the reference design, the gear frame); each body frame is given by its origin and its axes
X, Y, Z (Z = spin axis) as unit vectors in that frame.

The models are pydantic v2, frozen, with unknown fields forbidden and NaN/inf rejected, so a
misspelt or non-finite field fails with its path (``bodies.pinion.mass``) and the reason.
Use :func:`parse_design` to turn a mapping into a :class:`Design` with a
:class:`~solver.errors.SolverInputError` that lists every problem.

Examples
--------
>>> from solver.reference import reference_design
>>> d = reference_design()
>>> d.teeth.pinion, d.teeth.gear
(11, 41)
>>> round(d.ratio, 4)
3.7273
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from solver.errors import SolverInputError
from solver.fields import Integer, Name, Note, Number

FloatArray = npt.NDArray[np.float64]

#: Tolerance on unit length and orthogonality of frame axes and of the mesh line of action.
UNIT_TOLERANCE = 1e-6

Positive = Annotated[Number, Field(gt=0.0)]
NonNegative = Annotated[Number, Field(ge=0.0)]
Vector3 = tuple[Number, Number, Number]
Ratio = Annotated[Number, Field(ge=0.0, lt=1.0, description="damping ratio, dimensionless")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _unit(v: Vector3, what: str) -> Vector3:
    norm = float(np.linalg.norm(v))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise ValueError(f"{what} must be a unit vector, its length is {norm:.9g}")
    return v


class Frame(_Model):
    """A body frame: origin and axes in the global frame; Z is the spin axis."""

    origin: Vector3 = Field(description="origin O_l in the global frame, m")
    x: Vector3 = Field(description="unit axis X_l in the global frame")
    y: Vector3 = Field(description="unit axis Y_l in the global frame")
    z: Vector3 = Field(description="unit axis Z_l (spin axis) in the global frame")

    @model_validator(mode="after")
    def _orthonormal(self) -> Frame:
        for name in ("x", "y", "z"):
            _unit(getattr(self, name), f"axis {name}")
        a = self.axes
        off = float(np.max(np.abs(a.T @ a - np.eye(3))))
        if off > UNIT_TOLERANCE:
            raise ValueError(f"axes x, y, z are not orthonormal (largest |A^T A - I| = {off:.3g})")
        if np.linalg.det(a) < 0:
            raise ValueError("axes x, y, z are left-handed; z must equal x × y")
        return self

    @property
    def axes(self) -> FloatArray:
        """A_l, shape (3, 3): columns X_l, Y_l, Z_l in the global frame."""
        return np.array([self.x, self.y, self.z], dtype=np.float64).T

    @property
    def origin_array(self) -> FloatArray:
        """O_l, shape (3,), m."""
        return np.array(self.origin, dtype=np.float64)


class Frames(_Model):
    pinion: Frame
    gear: Frame


class Teeth(_Model):
    pinion: Integer = Field(ge=5, le=200, description="pinion tooth count N_p")
    gear: Integer = Field(ge=5, le=400, description="gear tooth count N_g")


class Geometry(_Model):
    """Blank geometry at the mean point; used by the built-in LTCA, not by the lumped model."""

    shaft_angle_deg: Number = Field(gt=0.0, lt=180.0, description="shaft angle Σ, degrees")
    hypoid_offset: Number = Field(ge=0.0, description="hypoid offset E, m (0 = spiral bevel)")
    gear_mean_pitch_radius: Positive = Field(description="gear mean pitch radius r_gm, m")
    pinion_mean_pitch_radius: Positive = Field(description="pinion mean pitch radius r_pm, m")
    gear_pitch_angle_deg: Number = Field(gt=0.0, lt=90.0, description="gear pitch angle Γ, deg")
    gear_mean_spiral_angle_deg: Number = Field(
        ge=0.0, lt=60.0, description="gear mean spiral angle β_g, degrees"
    )
    normal_pressure_angle_drive_deg: Number = Field(
        gt=0.0, lt=45.0, description="normal pressure angle of the drive flank, degrees"
    )
    normal_pressure_angle_coast_deg: Number = Field(
        gt=0.0, lt=45.0, description="normal pressure angle of the coast flank, degrees"
    )
    face_width: Positive = Field(description="gear face width, m")
    working_depth: Positive | None = Field(
        default=None, description="working depth, m; default 2 × mean normal module"
    )

    @model_validator(mode="after")
    def _sizes(self) -> Geometry:
        if self.face_width >= self.gear_mean_pitch_radius:
            raise ValueError(
                f"face_width {self.face_width} m must be smaller than "
                f"gear_mean_pitch_radius {self.gear_mean_pitch_radius} m"
            )
        return self


class EaseOff(_Model):
    """Ease-off (flank mismatch) of the built-in LTCA: separation at the contact-zone edges."""

    profile_crowning: NonNegative = Field(
        default=30e-6, description="separation at the ends of the path of contact, m"
    )
    lead_crowning: NonNegative = Field(
        default=10e-6, description="separation at the toe and heel (face ends), m"
    )


class Material(_Model):
    youngs_modulus: Positive = Field(default=2.06e11, description="Young's modulus E, Pa")
    poisson_ratio: Number = Field(default=0.3, gt=0.0, lt=0.5, description="Poisson's ratio")


class RigidBody(_Model):
    mass: Positive = Field(description="mass, kg")
    inertia: tuple[Positive, Positive, Positive] = Field(
        description="principal moments of inertia about X_l, Y_l, Z_l at O_l, kg·m²"
    )


class Rotor(_Model):
    inertia: Positive = Field(description="polar moment of inertia, kg·m²")


class Bodies(_Model):
    pinion: RigidBody
    gear: RigidBody
    engine: Rotor
    load: Rotor


class Support(_Model):
    """Lumped shaft-bearing support stiffness of one body, in its body frame.

    Either the 5 diagonal terms [k_x, k_y, k_z (N/m), k_θx, k_θy (N·m/rad)], or a full
    symmetric positive semi-definite 6×6 matrix over (x, y, z, θx, θy, θz) whose θz row and
    column are zero (torsion is carried by the shafts, not by the bearings).
    """

    stiffness: tuple[Number, ...] | tuple[tuple[Number, ...], ...]

    @field_validator("stiffness")
    @classmethod
    def _matrix(cls, v: Any) -> Any:
        expected = "5 diagonal terms [k_x, k_y, k_z, k_θx, k_θy] or a 6×6 matrix"
        if all(isinstance(x, float) for x in v):
            if len(v) != 5:
                raise ValueError(f"must be {expected}, got {len(v)} numbers")
            if any(x <= 0.0 for x in v):
                raise ValueError("the 5 diagonal terms must be positive")
            return v
        shapes = {len(row) for row in v}
        if len(v) != 6 or shapes != {6}:
            raise ValueError(f"must be {expected}, got {len(v)} rows of {sorted(shapes)} terms")
        k = np.array(v, dtype=np.float64)
        scale = float(np.max(np.abs(k)))
        if scale == 0.0 or float(np.max(np.abs(k - k.T))) > 1e-9 * scale:
            raise ValueError("the 6×6 stiffness matrix must be symmetric and non-zero")
        if np.any(k[5, :] != 0.0) or np.any(k[:, 5] != 0.0):
            raise ValueError("the θz row and column must be zero: torsion is carried by the shafts")
        if np.any(np.diag(k)[:5] <= 0.0):
            raise ValueError("the x, y, z, θx, θy diagonal terms must be positive")
        lam = np.linalg.eigvalsh(k[:5, :5])
        if lam[0] < -1e-9 * scale:
            raise ValueError(
                f"the 6×6 stiffness matrix is not positive semi-definite (λ_min={lam[0]:.3g})")
        return v

    def matrix(self) -> FloatArray:
        """K_l^b, shape (6, 6), in N/m, N/rad and N·m/rad, over (x, y, z, θx, θy, θz)."""
        if len(self.stiffness) == 5:
            diag = np.zeros(6)
            diag[:5] = np.asarray(self.stiffness, dtype=np.float64)
            return np.diag(diag)
        return np.array(self.stiffness, dtype=np.float64)


class Supports(_Model):
    pinion: Support
    gear: Support


class Shaft(_Model):
    torsional_stiffness: Positive = Field(description="torsional stiffness, N·m/rad")


class Shafts(_Model):
    engine_to_pinion: Shaft
    gear_to_load: Shaft


DampingModel = Literal["element", "modal"]


class Damping(_Model):
    """Viscous damping construction (docs/formulation.md §3.1).

    ``element``: c = 2ζ√(k m) per support (matrix form for a full 6×6), 2ζ√(k I_eq) per shaft,
    and mesh damping 2ζ_m√(k̄_m m_e), split over tooth pairs in proportion to their stiffness and
    active only in contact. ``modal``: C = M Φ diag(2 ζ ω_r) Φᵀ M from the mean-parameter modes,
    with ζ = ``modal_ratio`` (default: ``mesh_ratio``) for every elastic mode.
    """

    model: DampingModel = "element"
    support_ratio: Ratio = 0.03
    shaft_ratio: Ratio = 0.03
    mesh_ratio: Ratio = 0.03
    modal_ratio: Ratio | None = None

    @property
    def modal(self) -> float:
        return self.mesh_ratio if self.modal_ratio is None else self.modal_ratio


class MeshConstant(_Model):
    """A single-point mesh with constant parameters, for checks without LTCA data."""

    note: Note | None = None
    point: Vector3 = Field(description="mesh point in the global frame, m")
    line_of_action: Vector3 = Field(
        description="unit vector along the force on the gear (drive side), global frame"
    )
    stiffness: Positive = Field(description="mesh stiffness along the line of action, N/m")

    @field_validator("line_of_action")
    @classmethod
    def _loa_unit(cls, v: Vector3) -> Vector3:
        return _unit(v, "line_of_action")


class Operating(_Model):
    pinion_torque: Positive = Field(description="nominal pinion (engine) torque T_p, N·m")
    light_load_pinion_torque: Positive | None = Field(
        default=None, description="light-load pinion torque, N·m"
    )
    transmission_error_amplitude: Positive = Field(
        default=1e-6, description="TE excitation amplitude along the LOA, m"
    )


class Design(_Model):
    """A hypoid gear pair with its supports, driveline and operating point (SI units)."""

    name: Name = Field(min_length=1)
    note: Note | None = None
    teeth: Teeth
    frames: Frames
    geometry: Geometry
    bodies: Bodies
    supports: Supports
    shafts: Shafts
    damping: Damping = Damping()
    backlash: Positive = Field(description="total backlash B along the line of action, m")
    mesh_constant: MeshConstant | None = None
    ease_off: EaseOff = EaseOff()
    material: Material = Material()
    operating: Operating

    @model_validator(mode="after")
    def _consistent(self) -> Design:
        if self.teeth.gear < self.teeth.pinion:
            raise ValueError(
                f"teeth.gear ({self.teeth.gear}) must not be smaller than teeth.pinion "
                f"({self.teeth.pinion})"
            )
        return self

    @property
    def ratio(self) -> float:
        """Gear ratio N_g / N_p."""
        return self.teeth.gear / self.teeth.pinion

    @property
    def mesh_pitch(self) -> float:
        """Mesh period in pinion roll angle, Δφ = 2π / N_p, rad."""
        return 2.0 * np.pi / self.teeth.pinion


def format_validation_error(err: ValidationError, prefix: str = "") -> str:
    """One line per problem: ``field.path: reason``."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not str(p).startswith("tuple["))
        lines.append(f"{prefix}{loc or '(root)'}: {e['msg']}")
    return "\n".join(lines)


def parse_design(data: Mapping[str, Any]) -> Design:
    """Validate a mapping (parsed JSON) into a :class:`Design`.

    Raises
    ------
    SolverInputError
        Listing every invalid field as ``path: reason``.
    """
    try:
        return Design.model_validate(data)
    except ValidationError as err:
        raise SolverInputError("invalid design:\n" + format_validation_error(err)) from None
