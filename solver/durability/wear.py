"""Archard wear depth per tooth and mesh pass (docs/durability.md §8).

Archard's law in local form, dh = k_d p ds (k_d = k/H the dimensional wear coefficient, m²/N,
a calibrated input; 1e-16 … 1e-18 m²/N is the usual range for lubricated steel gears, the
papers' own values unverified). Single-point observation (Flodin & Andersson): the Hertz band,
half-width a, passes a point of member i's flank once per pass, sliding |v_s| relative to the
other flank for the time 2a / v_r,i, so the wear per pass is

    h_i = k_d · p_mean · 2a · |v_s| / v_r,i = k_d · w · |v_s| / v_r,i,

with w = F / L the load per unit contact-line length (p_mean 2a = w): independent of the
curvature (test vector T13, docs/durability.md §10).

Kinematics at the mean point P of the flank (the built-in LTCA's
:func:`~solver.ltca.builtin.ltca_geometry`, design frames): with both members turning positively
about their spin axes, Ω_g = Ω_p / u,

* v_p = Ω_p Z_p × (r − O_p), v_g = Ω_g Z_g × (r − O_g);
* sliding velocity v_s = (I − n nᵀ)(v_p − v_g), n the conjugate normal at P (n · (v_p − v_g) = 0
  there by conjugacy): profile *and* lengthwise sliding;
* rolling speed of member i, v_r,i = |v_i · e_⊥|, e_⊥ = n × ℓ the tangent direction across the
  contact line ℓ (projected on the tangent plane): the speed at which the band sweeps member
  i's surface. This neglects the tangential motion of the contact line itself, exact for
  involute gears (the contact moves along the common normal, and v_r,i reduces to ω_i ρ_i) and a
  simplification for hypoids.

The load per pass is the pass's *peak* force over L = b / cos β_b (the contact line across the
face, as in :mod:`solver.durability.stress`): an upper bound on the force at the moment the band
crosses the mean point. Wear is reported at the mean point only (no flank grid and no geometry
update: one wear step of the Ding & Kahraman loop).

Examples
--------
>>> f"{archard_wear_per_pass(1e-17, 1e6, 2.0, 10.0):.3g}"
'2e-12'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.durability.spectra import DutyCycle, classes_seen, flank_force, passes_per_block
from solver.durability.stress import contact_geometry
from solver.errors import SolverInputError
from solver.ltca.builtin import ltca_geometry
from solver.readonly import freeze_fields
from solver.vocabulary import FLANKS, MEMBERS, Flank, Member

FloatArray = npt.NDArray[np.float64]


def _non_negative(value: float, name: str, *, strict: bool = False) -> float:
    ok = isinstance(value, int | float) and math.isfinite(value)
    ok = ok and (value > 0.0 if strict else value >= 0.0)
    if not ok:
        raise SolverInputError(
            f"{name}: must be a finite number {'>' if strict else '≥'} 0, got {value!r}"
        )
    return float(value)


def archard_wear_per_pass(
    wear_coefficient: float, load_per_length: float, sliding_speed: float, rolling_speed: float
) -> float:
    """h = k_d w |v_s| / v_r, m per pass (k_d m²/N, w N/m, speeds m/s; v_r > 0)."""
    k = _non_negative(wear_coefficient, "wear_coefficient")
    w = _non_negative(load_per_length, "load_per_length")
    v_s = _non_negative(abs(sliding_speed), "sliding_speed")
    v_r = _non_negative(rolling_speed, "rolling_speed", strict=True)
    return k * w * v_s / v_r


def archard_wear_depth(
    wear_coefficient: float,
    mean_pressure: float,
    half_width: float,
    sliding_speed: float,
    rolling_speed: float,
) -> float:
    """h = k_d p_mean s with s = 2a |v_s| / v_r the sliding distance, m per pass.

    Parameters
    ----------
    wear_coefficient : float, m²/N
    mean_pressure : float, Pa
    half_width : float, m
        Hertz half-width a.
    sliding_speed : float, m/s
    rolling_speed : float, m/s
        > 0, of the member whose wear is wanted.
    """
    k = _non_negative(wear_coefficient, "wear_coefficient")
    p = _non_negative(mean_pressure, "mean_pressure")
    a = _non_negative(half_width, "half_width")
    v_s = _non_negative(abs(sliding_speed), "sliding_speed")
    v_r = _non_negative(rolling_speed, "rolling_speed", strict=True)
    return k * p * 2.0 * a * v_s / v_r


@dataclass(frozen=True, eq=False)
class MeshKinematics:
    """Surface velocities at the mean point of one flank (global frame).

    Attributes
    ----------
    point : ndarray, shape (3,), m
    normal : ndarray, shape (3,)
        Unit conjugate normal n.
    pinion_velocity, gear_velocity : ndarray, shape (3,), m/s
        v_p, v_g of the material points at P.
    sliding_velocity : ndarray, shape (3,), m/s
        v_s = (I − n nᵀ)(v_p − v_g).
    across_line : ndarray, shape (3,)
        e_⊥, the unit tangent across the contact line.
    rolling_speed_pinion, rolling_speed_gear : float, m/s
        |v_p · e_⊥|, |v_g · e_⊥|.
    """

    point: FloatArray
    normal: FloatArray
    pinion_velocity: FloatArray
    gear_velocity: FloatArray
    sliding_velocity: FloatArray
    across_line: FloatArray
    rolling_speed_pinion: float
    rolling_speed_gear: float

    def __post_init__(self) -> None:
        freeze_fields(self, (
            "point",
            "normal",
            "pinion_velocity",
            "gear_velocity",
            "sliding_velocity",
            "across_line",
        ))

    @property
    def sliding_speed(self) -> float:
        """|v_s|, m/s."""
        return float(np.linalg.norm(self.sliding_velocity))

    def rolling_speed(self, member: Member) -> float:
        """v_r of ``member``, m/s."""
        return self.rolling_speed_pinion if member == "pinion" else self.rolling_speed_gear


def mesh_kinematics(
    design: Design, pinion_speed_rpm: float, flank: Flank = "drive"
) -> MeshKinematics:
    """Sliding and rolling velocities at the flank's mean point (module docstring).

    Raises
    ------
    SolverInputError
        For a speed ≤ 0, an unknown flank or an inconsistent blank.
    """
    n_rpm = _non_negative(pinion_speed_rpm, "pinion_speed_rpm", strict=True)
    if flank not in FLANKS:
        raise SolverInputError(f"flank: must be one of {list(FLANKS)}, got {flank!r}")
    geom = ltca_geometry(design, flank=flank)
    r, n = geom.mean_point, geom.line_of_action
    omega_p = 2.0 * math.pi * n_rpm / 60.0
    omega_g = omega_p / design.ratio
    frames = design.frames
    v_p = omega_p * np.cross(frames.pinion.axes[:, 2], r - frames.pinion.origin_array)
    v_g = omega_g * np.cross(frames.gear.axes[:, 2], r - frames.gear.origin_array)
    tangent = np.eye(3) - np.outer(n, n)
    line = tangent @ geom.contact_line_direction
    across = np.cross(n, line / np.linalg.norm(line))
    return MeshKinematics(
        point=r,
        normal=n,
        pinion_velocity=v_p,
        gear_velocity=v_g,
        sliding_velocity=tangent @ (v_p - v_g),
        across_line=across,
        rolling_speed_pinion=abs(float(v_p @ across)),
        rolling_speed_gear=abs(float(v_g @ across)),
    )


@dataclass(frozen=True, eq=False)
class ToothWear:
    """Archard wear depth at the mean point per tooth of one member and flank, per block.

    Attributes
    ----------
    member : {"pinion", "gear"}
    flank : {"drive", "coast"}
    depth : ndarray, shape (n_teeth,), m
        Wear depth per block.
    max_depth_per_pass : ndarray, shape (n_teeth,), m
        Largest single-pass depth of the tooth over the block's points.
    wear_coefficient : float, m²/N
    line_length : float, m
        L of w = F / L.
    block_duration : float, s
    """

    member: Member
    flank: Flank
    depth: FloatArray
    max_depth_per_pass: FloatArray
    wear_coefficient: float
    line_length: float
    block_duration: float

    def __post_init__(self) -> None:
        for name in ("depth", "max_depth_per_pass"):
            arr = np.array(getattr(self, name), dtype=np.float64, copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)


def tooth_wear(
    duty: DutyCycle,
    design: Design,
    member: Member,
    flank: Flank,
    wear_coefficient: float,
) -> ToothWear:
    """Mean-point Archard wear per tooth over one block of ``duty`` (module docstring).

    Parameters
    ----------
    duty : DutyCycle
    design : Design
        Frames, blank geometry, teeth and material.
    member : {"pinion", "gear"}
    flank : {"drive", "coast"}
    wear_coefficient : float, m²/N
        k_d ≥ 0.

    Returns
    -------
    ToothWear

    Raises
    ------
    SolverInputError
        For an unknown member or flank, or a negative or non-finite ``wear_coefficient``.
    """
    if member not in MEMBERS:
        raise SolverInputError(f"member: must be one of {list(MEMBERS)}, got {member!r}")
    k_d = _non_negative(wear_coefficient, "wear_coefficient")
    length = contact_geometry(design, flank).line_length
    n_teeth = design.teeth.pinion if member == "pinion" else design.teeth.gear
    depth = np.zeros(n_teeth)
    worst = np.zeros(n_teeth)
    for point in duty.points:
        kin = mesh_kinematics(design, point.pinion_speed_rpm, flank)
        slip = kin.sliding_speed / kin.rolling_speed(member)
        sign = 1.0 if point.pinion_torque >= 0.0 else -1.0
        per_pass = [
            k_d * float(np.max(flank_force(f, flank, sign))) / length * slip
            for f in point.pass_forces
        ]
        n_pass = passes_per_block(point, member, design.ratio)
        for j in range(n_teeth):
            seen = classes_seen(j, n_teeth, point.period)
            depth[j] += n_pass * sum(per_pass[c] for c in seen) / len(seen)
            if n_pass > 0.0:
                worst[j] = max(worst[j], *(per_pass[c] for c in seen))
    return ToothWear(member, flank, depth, worst, k_d, length, duty.duration)
