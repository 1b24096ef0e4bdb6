"""One durability study over simulated points: duty cycle, damage per tooth, T_eq, K_v, wear.

The entry point for the command line and the service workers: :func:`durability_study` takes
the per-tooth histories of simulated operating points (:class:`SimulatedPoint`, e.g. read from
``hypodyn nltv``'s ``X.tooth.parquet``), a duty cycle built from them, the material and the
stress factors, and returns every product of docs/durability.md for both members, both flanks
and both failure modes.

Duty cycles refer to simulated points (:func:`duty_from_mapping`). The default duty
(:func:`default_duty`) gives every simulated point an equal share of the block at its simulated
torque. A duty point at another torque scales the simulated force history by |T|/T_sim: linear
in torque, which ignores the load dependence of the contact ratio and of the dynamics (an
approximation; simulate that torque for a faithful history).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from solver.design import Design
from solver.durability.damage import ToothDamage, equivalent_torque, tooth_damage, torque_exponent
from solver.durability.kv import (
    DynamicFactorMap,
    KvPoint,
    dynamic_factor,
    dynamic_factor_map,
    mesh_contact_loss,
    tooth_contact_loss,
)
from solver.durability.sn import MaterialData, iso_case_carburized
from solver.durability.spectra import DutyCycle, DutyPoint, duty_from_time_shares, tooth_spectra
from solver.durability.stress import MODES, Mode, StressFactors, reference_stress_factors
from solver.durability.wear import ToothWear, tooth_wear
from solver.errors import SolverInputError
from solver.vocabulary import FLANKS, MEMBERS, Flank, Member, ResidueMode

FloatArray = npt.NDArray[np.float64]
FactorTable = Mapping[tuple[Member, Flank], StressFactors]

_DUTY_FIELDS = {"name", "note", "block_duration_s", "points"}
_DUTY_POINT_FIELDS = {"point", "time_share", "duration_s", "pinion_torque", "label"}


def _frozen_tuple(values: Sequence[npt.ArrayLike]) -> tuple[FloatArray, ...]:
    out = []
    for v in values:
        arr = np.array(v, dtype=np.float64, copy=True)
        arr.flags.writeable = False
        out.append(arr)
    return tuple(out)


def pair_class_order(pairs: Iterable[int]) -> list[int]:
    """Pair labels in pair-class order: by P mod m (m the number of pairs of the point), then
    by label; the order :class:`SimulatedPoint` takes its histories in."""
    labels = list(pairs)
    m = len(labels)
    return sorted(labels, key=lambda p: (p % m, p))


@dataclass(frozen=True, eq=False)
class SimulatedPoint:
    """The per-tooth histories of one simulated operating point.

    Attributes
    ----------
    label : str
        Provenance (file and point).
    pinion_speed_rpm : float, rpm
    pinion_torque : float, N·m
        Torque the histories were simulated at.
    force : tuple of ndarray, each shape (n_k,), N
        One engagement per distinct pair class (in class order, module docstring of
        :mod:`solver.durability.spectra`).
    quasi_static_force : tuple of ndarray, each shape (n_k,), N
        The quasi-static shares at the same samples.
    regime : str or None
        The point summary's contact regime (``None`` if unknown).
    separation_fraction : float
        The point summary's fraction of samples with the whole mesh separated.
    """

    label: str
    pinion_speed_rpm: float
    pinion_torque: float
    force: tuple[FloatArray, ...]
    quasi_static_force: tuple[FloatArray, ...]
    regime: str | None = None
    separation_fraction: float = 0.0

    def __post_init__(self) -> None:
        if not self.force or len(self.force) != len(self.quasi_static_force):
            raise SolverInputError(
                f"{self.label or 'point'}: need one quasi-static history per force history "
                f"(got {len(self.force)} and {len(self.quasi_static_force)})"
            )
        object.__setattr__(self, "force", _frozen_tuple(self.force))
        object.__setattr__(self, "quasi_static_force", _frozen_tuple(self.quasi_static_force))

    def kv_point(self) -> KvPoint:
        """K_v,tooth of the point (the largest over its pair classes) with its contact loss."""
        kv = max(
            dynamic_factor(f, q) for f, q in zip(self.force, self.quasi_static_force, strict=True)
        )
        tooth_loss = any(
            tooth_contact_loss(f, q)
            for f, q in zip(self.force, self.quasi_static_force, strict=True)
        )
        mesh_loss = self.regime is not None and mesh_contact_loss(
            self.regime, self.separation_fraction
        )
        return KvPoint(
            self.pinion_speed_rpm, self.pinion_torque, kv, mesh_loss, tooth_loss, self.label
        )


def default_duty(points: Sequence[SimulatedPoint], block_duration: float) -> DutyCycle:
    """Every simulated point at its own torque, with equal time shares of the block (s)."""
    if not points:
        raise SolverInputError("points: need at least one simulated point")
    return duty_from_time_shares(
        [p.pinion_torque for p in points],
        [p.pinion_speed_rpm for p in points],
        [1.0] * len(points),
        [p.force for p in points],
        block_duration,
        [p.label for p in points],
    )


def _pick(points: Sequence[SimulatedPoint], ref: Any, where: str) -> SimulatedPoint:
    if isinstance(ref, bool) or not isinstance(ref, int | str):
        raise SolverInputError(f"{where}.point: must be an index or a label, got {ref!r}")
    if isinstance(ref, int):
        if not 0 <= ref < len(points):
            raise SolverInputError(
                f"{where}.point: index {ref} is not one of the {len(points)} simulated points"
            )
        return points[ref]
    for p in points:
        if p.label == ref or p.label.endswith(f"#{ref}"):
            return p
    raise SolverInputError(
        f"{where}.point: no simulated point labelled {ref!r} (have {[p.label for p in points]})"
    )


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SolverInputError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def _duty_point(
    entry: Any, points: Sequence[SimulatedPoint], where: str
) -> tuple[SimulatedPoint, float, Mapping[str, Any]]:
    """(simulated point, torque, entry) of one duty entry."""
    if not isinstance(entry, Mapping):
        raise SolverInputError(f"{where}: must be an object")
    unknown = sorted(set(entry) - _DUTY_POINT_FIELDS)
    if unknown:
        raise SolverInputError(
            f"{where}.{unknown[0]}: unknown field (allowed: {sorted(_DUTY_POINT_FIELDS)})"
        )
    if "point" not in entry:
        raise SolverInputError(f"{where}.point: missing (an index or a label of a simulated point)")
    sim = _pick(points, entry["point"], where)
    torque = _number(entry.get("pinion_torque", sim.pinion_torque), f"{where}.pinion_torque")
    if torque == 0.0:
        raise SolverInputError(f"{where}.pinion_torque: must not be 0")
    return sim, torque, entry


def duty_from_mapping(
    data: Mapping[str, Any], points: Sequence[SimulatedPoint], *, block_duration: float
) -> DutyCycle:
    """A duty cycle from a mapping (parsed JSON) whose points refer to simulated points.

    Parameters
    ----------
    data : mapping
        ``{"block_duration_s": s, "points": [{"point": index or label, "time_share": α or
        "duration_s": t, "pinion_torque": N·m (optional, default the simulated torque),
        "label": str}, ...]}``; all points give ``time_share`` or all give ``duration_s``.
    points : sequence of SimulatedPoint
    block_duration : float, s
        Block duration for time shares when ``block_duration_s`` is absent.

    Returns
    -------
    DutyCycle
        Forces scaled by |T|/T_sim where a point's torque differs from the simulated one.

    Raises
    ------
    SolverInputError
        Naming the field (``duty.points[1].time_share``) for unknown fields, missing or mixed
        shares and durations, negative values or unknown points.
    """
    if not isinstance(data, Mapping):
        raise SolverInputError("duty: must be an object")
    unknown = sorted(set(data) - _DUTY_FIELDS)
    if unknown:
        raise SolverInputError(
            f"duty.{unknown[0]}: unknown field (allowed: {sorted(_DUTY_FIELDS)})"
        )
    raw = data.get("points")
    if not isinstance(raw, Sequence) or isinstance(raw, str) or not raw:
        raise SolverInputError("duty.points: must be a non-empty list of operating points")
    entries = [_duty_point(e, points, f"duty.points[{i}]") for i, e in enumerate(raw)]
    kinds = {("time_share" in e, "duration_s" in e) for _, _, e in entries}
    if kinds not in ({(True, False)}, {(False, True)}):
        raise SolverInputError(
            "duty.points: every point needs a time_share, or every point a duration_s (not both)"
        )
    use_shares = kinds == {(True, False)}
    key = "time_share" if use_shares else "duration_s"
    values = [_number(e[key], f"duty.points[{i}].{key}") for i, (_, _, e) in enumerate(entries)]
    for i, v in enumerate(values):
        if v < 0.0:
            raise SolverInputError(f"duty.points[{i}].{key}: must be ≥ 0, got {v!r}")
    forces = [tuple(f * (abs(t) / sim.pinion_torque) for f in sim.force) for sim, t, _ in entries]
    labels = [str(e.get("label", sim.label)) for sim, _, e in entries]
    torques = [t for _, t, _ in entries]
    speeds = [sim.pinion_speed_rpm for sim, _, _ in entries]
    if use_shares:
        block = _number(data.get("block_duration_s", block_duration), "duty.block_duration_s")
        return duty_from_time_shares(torques, speeds, values, forces, block, labels)
    return DutyCycle(
        tuple(
            DutyPoint(t, n, d, f, lab)
            for t, n, d, f, lab in zip(torques, speeds, values, forces, labels, strict=True)
        )
    )


def stress_factors_from_mapping(
    data: Mapping[str, Any], design: Design
) -> dict[tuple[Member, Flank], StressFactors]:
    """Stress factors per member and flank from a mapping; missing ones from the blank.

    ``{"pinion": {"drive": {"bending": c_F (Pa/N), "contact": c_H (Pa/√N)}, "coast": ...},
    "gear": ...}``; any member, flank or factor left out is derived by
    :func:`~solver.durability.stress.reference_stress_factors`.

    Raises
    ------
    SolverInputError
        Naming the field (``stress_factors.pinion.drive.bending``).
    """
    if not isinstance(data, Mapping):
        raise SolverInputError("stress_factors: must be an object")
    out: dict[tuple[Member, Flank], StressFactors] = {}
    _known(data, set(MEMBERS), "stress_factors")
    for member in MEMBERS:
        per_member = data.get(member, {})
        _known(per_member, set(FLANKS), f"stress_factors.{member}")
        for flank in FLANKS:
            given = per_member.get(flank, {})
            where = f"stress_factors.{member}.{flank}"
            _known(given, set(MODES), where)
            ref = reference_stress_factors(design, member, flank)
            values = {m: _number(given.get(m, ref.factor(m)), f"{where}.{m}") for m in MODES}
            source = (
                "user"
                if set(given) == set(MODES)
                else (f"user {sorted(given)}; rest {ref.source}" if given else ref.source)
            )
            try:
                out[(member, flank)] = StressFactors(values["bending"], values["contact"], source)
            except SolverInputError as exc:
                raise SolverInputError(f"{where}: {exc}") from None
    return out


def _known(data: Any, allowed: set[str], where: str) -> None:
    if not isinstance(data, Mapping):
        raise SolverInputError(f"{where}: must be an object")
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise SolverInputError(f"{where}.{unknown[0]}: unknown field (allowed: {sorted(allowed)})")


@dataclass(frozen=True, eq=False)
class DurabilityStudy:
    """Every durability product of one duty cycle.

    Attributes
    ----------
    duty : DutyCycle
    material : MaterialData
    damage : tuple of ToothDamage
        One per (member, flank, mode), in ``MEMBERS`` × ``FLANKS`` × ``MODES`` order.
    equivalent_torque : dict
        Mode → (exponent p, T_eq in N·m), weighted by pinion revolutions.
    dynamic_factor : DynamicFactorMap
        K_v of the simulated points.
    wear : tuple of ToothWear
        One per (member, flank) when a wear coefficient was given, else empty.
    residue : {"half", "periodic"}
    required_life : float, s
    """

    duty: DutyCycle
    material: MaterialData
    damage: tuple[ToothDamage, ...]
    equivalent_torque: dict[Mode, tuple[float, float]]
    dynamic_factor: DynamicFactorMap
    wear: tuple[ToothWear, ...]
    residue: ResidueMode
    required_life: float

    def result(self, member: Member, flank: Flank, mode: Mode) -> ToothDamage:
        """The damage result of one member, flank and mode."""
        for r in self.damage:
            if (r.member, r.flank, r.mode) == (member, flank, mode):
                return r
        raise SolverInputError(f"no result for {member}/{flank}/{mode}")


def durability_study(
    design: Design,
    points: Sequence[SimulatedPoint],
    duty: DutyCycle,
    *,
    material: MaterialData | None = None,
    stress_factors: FactorTable | None = None,
    required_life: float,
    residue: ResidueMode = "half",
    wear_coefficient: float | None = None,
) -> DurabilityStudy:
    """Damage, life and safety factors per tooth, T_eq, K_v map and (optionally) wear.

    Parameters
    ----------
    design : Design
        Tooth counts, blank geometry (derived stress factors, wear kinematics) and material.
    points : sequence of SimulatedPoint
        The simulated points (for the K_v map).
    duty : DutyCycle
        The block (e.g. :func:`default_duty` or :func:`duty_from_mapping` of ``points``).
    material : MaterialData, optional
        Default :func:`~solver.durability.sn.iso_case_carburized`.
    stress_factors : mapping (member, flank) → StressFactors, optional
        Missing entries are derived from the blank
        (:func:`~solver.durability.stress.reference_stress_factors`). No K_v inside.
    required_life : float, s
        Life at which the safety factors are taken.
    residue : {"half", "periodic"}
        Counting convention (identical for pass histories that start and end at zero force).
    wear_coefficient : float, m²/N, optional
        Archard k_d; no wear without it.

    Returns
    -------
    DurabilityStudy

    Raises
    ------
    SolverInputError
        From the parts, naming the field.
    """
    mat = material or iso_case_carburized()
    factors = dict(stress_factors or {})
    z_p, z_g = design.teeth.pinion, design.teeth.gear
    damage: list[ToothDamage] = []
    for member in MEMBERS:
        for flank in FLANKS:
            spectra = tooth_spectra(duty, member, flank, z_p, z_g, residue=residue)
            f = factors.get((member, flank)) or reference_stress_factors(design, member, flank)
            damage.extend(
                tooth_damage(spectra, f, mode, mat, required_life=required_life) for mode in MODES
            )
    t_eq: dict[Mode, tuple[float, float]] = {}
    for mode in MODES:
        p = torque_exponent(mat.curve(mode), mode)
        t_eq[mode] = (p, equivalent_torque(duty, p))
    wear: tuple[ToothWear, ...] = ()
    if wear_coefficient is not None:
        wear = tuple(
            tooth_wear(duty, design, member, flank, wear_coefficient)
            for member in MEMBERS
            for flank in FLANKS
        )
    return DurabilityStudy(
        duty=duty,
        material=mat,
        damage=tuple(damage),
        equivalent_torque=t_eq,
        dynamic_factor=dynamic_factor_map([p.kv_point() for p in points]),
        wear=wear,
        residue=residue,
        required_life=required_life,
    )
