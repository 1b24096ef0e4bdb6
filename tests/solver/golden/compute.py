"""The golden master: numbers of the reference design that a refactor must not move.

:func:`compute` evaluates the reference design (``solver/data/reference-design.json``) through
every stage of the solver: the built-in LTCA and its single- and multi-point mesh synthesis,
the undamped modes (constant mesh and synthesized mesh), an LTI frequency-response table, a
short NLTV sweep of the multi-point mesh with its per-tooth force histories, and a
continuation sweep of the constant mesh through the backlash contact-loss band. The result is
plain JSON; ``reference.json`` next to this file holds the values the solver gave when the
golden master was recorded, and ``tests/solver/golden/test_golden_master.py`` compares them.

Regenerate only when an issue says a number must move, and say so in the commit:

    python -m tests.solver.golden.compute --write
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from solver.linear import frequency_response, modes
from solver.ltca.builtin import generate_ltca
from solver.mesh_params import constant_mesh
from solver.model import build_model, static_equilibrium
from solver.nltv.history import all_tooth_histories
from solver.nltv.outputs import summarize
from solver.nltv.sweep import sweep
from solver.nltv.system import NltvOptions, build_nltv_system
from solver.reference import reference_design
from solver.synthesis import synthesize

REFERENCE = Path(__file__).with_name("reference.json")
#: Mesh frequencies of the LTI table, Hz.
LTI_FREQUENCIES_HZ = (250.0, 1000.0, 2000.0, 3000.0, 3800.0, 4000.0, 4500.0)
#: Mesh frequencies of the multi-point NLTV sweep, Hz (independent points).
NLTV_FREQUENCIES_HZ = (400.0, 1700.0, 3000.0, 4040.0)
#: The constant-mesh continuation sweep into backlash contact loss (50 N·m, 4 µm TE): mesh
#: frequencies on both sides of the jump, Hz. (The fold itself, 2800–3000 Hz, holds orbits
#: of marginal stability whose recorded window depends on rounding; it is left out.)
CONTINUATION_TORQUE_N_M = 50.0
CONTINUATION_TE_M = 4e-6
CONTINUATION_FREQUENCIES_HZ = (2400.0, 2600.0, 3200.0, 3400.0, 3600.0)
NLTV_OPTIONS = NltvOptions(record_cycles=16)


def _floats(x: Any) -> Any:
    """Arrays and numpy scalars as nested lists of Python numbers (NaN as None)."""
    arr = np.asarray(x)
    if np.iscomplexobj(arr):
        arr = np.abs(arr)
    values = arr.astype(np.float64).tolist()

    def clean(v: Any) -> Any:
        if isinstance(v, list):
            return [clean(u) for u in v]
        return None if not np.isfinite(v) else float(v)

    return clean(values)


def _mesh(table: Any) -> dict[str, Any]:
    mean = table.mean()
    return {"pairs": [int(p) for p in mean.pairs], "contact_ratio": float(table.contact_ratio),
            "stiffness_n_per_m": _floats(mean.stiffness), "force_n": _floats(mean.force),
            "te_loaded_m": _floats(mean.te_loaded), "te_unloaded_m": _floats(mean.te_unloaded),
            "lambda_pz_m": _floats(mean.h_pinion[:, 5]),
            "lambda_gz_m": _floats(mean.h_gear[:, 5])}


def _point(system: Any, steady: Any, histories: bool) -> dict[str, Any]:
    s = summarize(system, steady)
    out: dict[str, Any] = {
        "mesh_frequency_hz": float(steady.mesh_frequency_hz), "status": s.status,
        "period": int(s.period), "cycles": int(s.cycles), "regime": s.regime,
        "dte_rms_m": float(s.dte_rms), "dte_peak_to_peak_m": float(s.dte_peak_to_peak),
        "angular_dte_rms_rad": float(s.angular_dte_rms),
        "mean_force_n": float(s.mean_force), "dynamic_force_rms_n": float(s.dynamic_force_rms),
        "dynamic_factor": float(s.dynamic_factor),
        "separation_fraction": float(s.separation_fraction),
        "force_harmonics_n": _floats(s.force_harmonics),
        "interface_force_max_n": _floats(s.interface_force_max),
        "interface_increment_rms_n": _floats(s.interface_increment_rms),
    }
    if histories:
        out["tooth_histories"] = [
            {"pair": int(h.pair), "samples": int(h.force.size),
             "max_force_n": float(np.max(h.force)),
             "max_quasi_static_force_n": float(np.max(h.quasi_static_force)),
             "force_sum_n": float(np.sum(h.force))}
            for h in all_tooth_histories(system, steady)]
    return out


def compute() -> dict[str, Any]:
    """Every golden number, as JSON-ready data (see the module docstring)."""
    design = reference_design()
    torque = design.operating.pinion_torque
    constant = constant_mesh(design)
    constant_model = build_model(design, constant)
    static = static_equilibrium(constant_model)
    ltca = generate_ltca(design, [torque])
    multi = synthesize(ltca, design, model="multi")
    single = synthesize(ltca, design, model="single")
    multi_model = build_model(design, multi.mean())
    single_model = build_model(design, single.mean())

    def modal(model: Any) -> dict[str, Any]:
        m = modes(model)
        return {"natural_frequencies_hz": _floats(m.natural_frequencies_hz),
                "mesh_energy_fraction": _floats(m.mesh_energy_fraction)}

    fr = frequency_response(multi_model, np.array(LTI_FREQUENCIES_HZ))
    system = build_nltv_system(design, multi)
    points = sweep(system, NLTV_FREQUENCIES_HZ, options=NLTV_OPTIONS, workers=2)
    low = build_nltv_system(design, constant, te_amplitude=np.array([CONTINUATION_TE_M + 0j]),
                            pinion_torque=CONTINUATION_TORQUE_N_M)
    cont = sweep(low, CONTINUATION_FREQUENCIES_HZ, mode="continuation", direction="both",
                 options=NLTV_OPTIONS, workers=2)
    return {
        "design": design.name,
        "static": {"mesh_force_n": _floats(static.mesh_force),
                   "load_torque_n_m": float(static.load_torque)},
        "mesh": {"multi": _mesh(multi), "single": _mesh(single)},
        "modes": {"constant": modal(constant_model), "multi": modal(multi_model),
                  "single": modal(single_model)},
        "lti": {"mesh_frequencies_hz": list(LTI_FREQUENCIES_HZ),
                "angular_dte_rad": _floats(fr.angular_dte),
                "net_force_loa_n": _floats(fr.net_force_loa),
                "mesh_force_n": _floats(fr.mesh_force), "dte_m": _floats(fr.dte)},
        "nltv_multi": [_point(system, s, histories=True)
                       for s in points.sweeps["independent"]],
        "nltv_continuation": {
            direction: [_point(low, s, histories=False) for s in states]
            for direction, states in cont.sweeps.items()},
        "nltv_continuation_jumps": [[j.direction, j.from_hz, j.to_hz] for j in cont.jumps],
        "nltv_continuation_hysteresis_hz": [list(b) for b in cont.hysteresis_hz],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"overwrite {REFERENCE.name}")
    args = parser.parse_args(argv)
    text = json.dumps(compute(), indent=1, allow_nan=False) + "\n"
    if args.write:
        REFERENCE.write_text(text, encoding="utf-8")
        print(f"wrote {REFERENCE}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
