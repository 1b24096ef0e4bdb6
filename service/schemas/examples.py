"""Request examples of the OpenAPI document: what Swagger UI's "Try it out" starts from.

Every example here is accepted by the API as it stands (tests/service/api/test_openapi_examples.py
posts each one from the served document and expects a 2xx), in the order a user goes: a design
(the reference design, ``solver/data/reference-design.json``), an LTCA upload's provenance
fields, a study of that design, and a durability analysis of the finished study. A study
example names :data:`DESIGN_ID_PLACEHOLDER`: replace it with the ``id`` that
``POST /api/v1/designs`` answered. Values in SI units unless a name says otherwise (speeds in
rpm, durations in s, lives in h).

Each mapping is FastAPI's ``openapi_examples``: name → ``{summary, description, value}``.
"""

from __future__ import annotations

from typing import Any

from solver.reference import reference_design_dict

#: Stands for "the id of your design" in the study examples (no design has it).
DESIGN_ID_PLACEHOLDER = "00000000-0000-4000-8000-000000000000"
_REPLACE_ID = (" Replace `design_id` with the `id` that POST /api/v1/designs answered (create "
               "the design from its example first).")

#: POST /api/v1/designs.
DESIGN_EXAMPLES: dict[str, Any] = {
    "reference": {
        "summary": "The reference design: an 11 × 41 automotive hypoid pair",
        "description": "solver/data/reference-design.json, SI units (m, kg, kg·m², N/m, "
                       "N·m/rad, N·m, rad); coordinates in the gear frame.",
        "value": reference_design_dict(),
    },
}

#: The sweep of the durability examples: mesh frequencies (Hz) 500 and 1750, i.e. pinion
#: speeds 60·f/11 = 2727.27 and 9545.45 rpm for the 11-tooth pinion of the reference design.
_DURABILITY_SWEEP = {"start_hz": 500.0, "stop_hz": 1750.0, "n": 2}

#: POST /api/v1/studies.
STUDY_EXAMPLES: dict[str, Any] = {
    "torque-sweep": {
        "summary": "NLTV sweep at two torques (durability-ready; seconds)",
        "description": "Two runs (pinion torque 200 and 400 N·m), each an NLTV steady-state "
                       "sweep at mesh frequencies 500 and 1750 Hz with the multi-point mesh "
                       "of the built-in LTCA, per-tooth force histories stored: the input of "
                       "the durability examples." + _REPLACE_ID,
        "value": {
            "design_id": DESIGN_ID_PLACEHOLDER,
            "spec": {
                "name": "durability: two torques, two speeds",
                "mesh": {"kind": "builtin", "model": "multi"},
                "analysis": {"kind": "nltv", "record_cycles": 8,
                             "sweep": _DURABILITY_SWEEP},
                "space": {"kind": "list",
                          "parameters": {"operating.pinion_torque": [200.0, 400.0]}},
            },
        },
    },
    "damping-lhs": {
        "summary": "Latin hypercube over mesh damping and pinion support stiffness (6 runs)",
        "description": "Six runs sampled (seed 7) over the mesh damping ratio and the "
                       "pinion's first support stiffness (N/m); each an NLTV continuation "
                       "sweep up and down from 600 to 3000 Hz (12 points) on the multi-point "
                       "built-in mesh, so jumps and hysteresis show." + _REPLACE_ID,
        "value": {
            "design_id": DESIGN_ID_PLACEHOLDER,
            "spec": {
                "name": "damping × support stiffness",
                "mesh": {"kind": "builtin"},
                "analysis": {"kind": "nltv", "record_cycles": 16,
                             "sweep": {"start_hz": 600.0, "stop_hz": 3000.0, "n": 12,
                                       "mode": "continuation", "direction": "both"}},
                "space": {"kind": "lhs", "n": 6, "seed": 7, "parameters": {
                    "damping.mesh_ratio": {"low": 0.02, "high": 0.08},
                    "supports.pinion.stiffness[0]": {"low": 2.0e8, "high": 8.0e8}}},
            },
        },
    },
    "saltelli": {
        "summary": "Saltelli design for Sobol' indices over torque and mesh damping (48 runs)",
        "description": "8 base samples (seed 1) of a Saltelli design over the pinion torque "
                       "and the mesh damping ratio, second order: 8 × (2·2 + 2) = 48 runs, "
                       "each an LTI frequency response on the design's constant mesh (20 "
                       "points, 500-4500 Hz). Once completed, GET /studies/{id}/sensitivity"
                       "?kpi=max_dte_rms gives S1, ST and S2." + _REPLACE_ID,
        "value": {
            "design_id": DESIGN_ID_PLACEHOLDER,
            "spec": {
                "name": "sensitivity of DTE to torque and mesh damping",
                "mesh": {"kind": "constant"},
                "analysis": {"kind": "lti",
                             "sweep": {"start_hz": 500.0, "stop_hz": 4500.0, "n": 20}},
                "space": {"kind": "saltelli", "n": 8, "seed": 1, "parameters": {
                    "operating.pinion_torque": {"low": 50.0, "high": 300.0},
                    "damping.mesh_ratio": {"low": 0.02, "high": 0.06}}},
            },
        },
    },
    "modes": {
        "summary": "Natural frequencies of the design as it is (seconds)",
        "description": "One run: the modes of the 14-DOF model with the constant "
                       "(time-averaged) mesh." + _REPLACE_ID,
        "value": {
            "design_id": DESIGN_ID_PLACEHOLDER,
            "spec": {"name": "modes", "mesh": {"kind": "constant"},
                     "analysis": {"kind": "modes"}},
        },
    },
}

#: POST /api/v1/studies/{study_id}/derive (for a study of the example 'torque-sweep').
DERIVE_EXAMPLES: dict[str, Any] = {
    "more-torques": {
        "summary": "One more torque: the two existing runs reused, one computed",
        "description": "For the study example 'torque-sweep': the torque list becomes 200, 400 "
                       "and 600 N·m; the runs at 200 and 400 N·m copy the parent's results "
                       "(`reused_from`), only 600 N·m is computed.",
        "value": {"patch": [{"op": "replace", "path": "/space/parameters/operating.pinion_torque",
                             "value": [200.0, 400.0, 600.0]}],
                  "name": "three torques"},
    },
    "another-backlash": {
        "summary": "Both torques again at another backlash (every run computed)",
        "description": "Adds the backlash (m) to the parameter space, one value per run of the "
                       "list space; a new design variant, so nothing is reused.",
        "value": {"patch": [{"op": "add", "path": "/space/parameters/backlash",
                             "value": [1.2e-4, 1.2e-4]}]},
    },
}

#: POST /api/v1/studies/{study_id}/durability and /api/v1/runs/{run_id}/durability.
DURABILITY_EXAMPLES: dict[str, Any] = {
    "defaults": {
        "summary": "Every default",
        "description": "Every simulated point at its own torque with an equal share of the "
                       "default block, case-carburized steel (ISO 6336 Eh MQ), stress factors "
                       "from the blank, the default required life, Miner elementary and "
                       "Haibach.",
        "value": {},
    },
    "duty-cycle": {
        "summary": "A two-point duty cycle, 3000 h required life",
        "description": "For the study example 'torque-sweep' (or one of its runs): 3000 s at "
                       "2727.27 rpm and 400 N·m, 600 s at 9545.45 rpm and 200 N·m per block, "
                       "the speeds of its 500 and 1750 Hz mesh frequencies.",
        "value": {
            "required_life_h": 3000.0,
            "duty": [
                {"pinion_speed_rpm": 2727.27, "pinion_torque": 400.0, "duration_s": 3000.0},
                {"pinion_speed_rpm": 9545.45, "pinion_torque": 200.0, "duration_s": 600.0},
            ],
        },
    },
    "miner-and-wear": {
        "summary": "All three Miner variants, closed rainflow residue, Archard wear",
        "description": "The default duty; damage by the original, elementary and Haibach "
                       "Miner rules, the residue closed periodically, wear with k_d = 1e-16 "
                       "m²/N, safety factors at 5000 h.",
        "value": {
            "required_life_h": 5000.0,
            "miner_variants": ["original", "elementary", "haibach"],
            "residue": "periodic",
            "wear_coefficient": 1.0e-16,
        },
    },
}

#: The query parameters of POST /api/v1/designs/{design_id}/ltca (the file itself comes from
#: another program, or from ``hypodyn ltca synth DESIGN``).
LTCA_SOURCE_TOOL_EXAMPLES: dict[str, Any] = {
    "masta": {"summary": "A commercial LTCA", "value": "MASTA"},
    "builtin": {"summary": "hypodyn's built-in LTCA", "value": "hypodyn-builtin"},
}
LTCA_SOURCE_VERSION_EXAMPLES: dict[str, Any] = {
    "version": {"summary": "The producing program's version", "value": "14.0.1"},
}
LTCA_NOTES_EXAMPLES: dict[str, Any] = {
    "notes": {"summary": "Provenance notes",
              "value": "drive flank, nominal ease-off, exported 2026-12-01 by the gear lab"},
}
