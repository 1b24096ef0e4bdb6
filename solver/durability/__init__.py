"""Durability from per-tooth dynamic force histories: cycles, stress, S-N, damage, K_v, wear.

Pure numerics, SI units (N, Pa, m, s; speeds in rpm and torques in N·m where the names say
so), no I/O. The pipeline (docs/durability.md):

1. :func:`count_cycles` / :func:`count_pass_train`: rainflow counting (ASTM E1049, residue
   convention pinned) of one tooth's pass history;
2. :class:`DutyCycle` of :class:`DutyPoint` (torque, speed, duration, pass histories) →
   :func:`tooth_spectra`: force cycles per tooth and flank per block; :func:`load_distribution`
   for LDD/LRD;
3. :class:`StressFactors` (user or :func:`reference_stress_factors`): σ_F = c_F F, σ_H = c_H √F,
   no K_v (the simulated force holds the dynamics);
4. :class:`SNCurve` / :class:`MaterialData` (:func:`iso_case_carburized` defaults) →
   :func:`tooth_damage`: Miner damage, life and safety factor per tooth; :func:`equivalent_torque`;
5. :func:`dynamic_factor_map` for K_v(speed, torque) with contact-loss masks;
6. :func:`tooth_wear`: Archard wear depth at the mean point;
7. :func:`durability_study`: all of it for simulated points (:class:`SimulatedPoint`) and a duty
   cycle (:func:`default_duty`, :func:`duty_from_mapping`), for the CLI and the workers.
"""

from solver.durability.cycles import CycleSpectrum, concatenate, count_cycles, count_pass_train
from solver.durability.damage import (
    ToothDamage,
    equivalent_load,
    equivalent_torque,
    life_blocks,
    miner_damage,
    safety_factor,
    tooth_damage,
    torque_exponent,
)
from solver.durability.kv import (
    DynamicFactorMap,
    KvPoint,
    dynamic_factor,
    dynamic_factor_map,
    mesh_contact_loss,
    tooth_contact_loss,
)
from solver.durability.sn import MaterialData, SNCurve, iso_case_carburized, material_from_mapping
from solver.durability.spectra import (
    DutyCycle,
    DutyPoint,
    LoadDistribution,
    ToothSpectra,
    duty_from_time_shares,
    duty_load_distribution,
    flank_force,
    load_distribution,
    passes_per_block,
    tooth_spectra,
)
from solver.durability.stress import (
    DEFAULT_FORM_FACTOR,
    MODES,
    ContactGeometry,
    HertzContact,
    Mode,
    StressFactors,
    contact_geometry,
    contact_stress,
    effective_modulus,
    hertz_line_contact,
    reference_stress_factors,
    root_stress,
    stress_spectrum,
)
from solver.durability.study import (
    DurabilityStudy,
    SimulatedPoint,
    default_duty,
    durability_study,
    duty_from_mapping,
    pair_class_order,
    stress_factors_from_mapping,
)
from solver.durability.wear import (
    MeshKinematics,
    ToothWear,
    archard_wear_depth,
    archard_wear_per_pass,
    mesh_kinematics,
    tooth_wear,
)
from solver.vocabulary import (
    FLANKS,
    MEMBERS,
    MINER_VARIANTS,
    RESIDUE_MODES,
    Flank,
    Member,
    MinerVariant,
    ResidueMode,
)

__all__ = [
    "DEFAULT_FORM_FACTOR",
    "FLANKS",
    "MEMBERS",
    "MINER_VARIANTS",
    "MODES",
    "RESIDUE_MODES",
    "ContactGeometry",
    "CycleSpectrum",
    "DurabilityStudy",
    "DutyCycle",
    "DutyPoint",
    "DynamicFactorMap",
    "Flank",
    "HertzContact",
    "KvPoint",
    "LoadDistribution",
    "MaterialData",
    "Member",
    "MeshKinematics",
    "MinerVariant",
    "Mode",
    "ResidueMode",
    "SNCurve",
    "SimulatedPoint",
    "StressFactors",
    "ToothDamage",
    "ToothSpectra",
    "ToothWear",
    "archard_wear_depth",
    "archard_wear_per_pass",
    "concatenate",
    "contact_geometry",
    "contact_stress",
    "count_cycles",
    "count_pass_train",
    "default_duty",
    "durability_study",
    "duty_from_mapping",
    "duty_from_time_shares",
    "duty_load_distribution",
    "dynamic_factor",
    "dynamic_factor_map",
    "effective_modulus",
    "equivalent_load",
    "equivalent_torque",
    "flank_force",
    "hertz_line_contact",
    "iso_case_carburized",
    "life_blocks",
    "load_distribution",
    "material_from_mapping",
    "mesh_contact_loss",
    "mesh_kinematics",
    "miner_damage",
    "pair_class_order",
    "passes_per_block",
    "reference_stress_factors",
    "root_stress",
    "safety_factor",
    "stress_factors_from_mapping",
    "stress_spectrum",
    "tooth_contact_loss",
    "tooth_damage",
    "tooth_spectra",
    "tooth_wear",
    "torque_exponent",
]
