"""``hypodyn demo``: the reference design end to end, with plots and a summary."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from service.cli.common import console, err_console, save_figure

if TYPE_CHECKING:
    import numpy as np

    from solver.design import Design


def _peaks(freqs: np.ndarray, amp: np.ndarray, n: int = 4) -> list[float]:
    """Frequencies of the ``n`` largest local maxima of ``amp``, ascending."""
    import numpy as np

    inner = np.flatnonzero((amp[1:-1] > amp[:-2]) & (amp[1:-1] >= amp[2:])) + 1
    top = inner[np.argsort(amp[inner])[::-1][:n]]
    return sorted(float(freqs[i]) for i in top)


def run_demo(out: Path, as_json: bool = False) -> dict[str, Any]:
    """Run every analysis on the reference design; write PNGs, CSVs and summary.json to out."""
    import numpy as np

    from service.plots import (
        campbell_figure,
        frequency_response_figure,
        mesh_parameters_figure,
        modes_figure,
    )
    from service.reports import frequency_table_csv, mesh_rows, modes_payload
    from solver.linear import campbell, compare_models, frequency_response, modes
    from solver.ltca.builtin import generate_ltca
    from solver.ltca.format import dumps_csv
    from solver.mesh_params import constant_mesh
    from solver.model import build_model, static_equilibrium
    from solver.reference import reference_design
    from solver.synthesis import synthesize

    start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    design = reference_design()
    t_nom = design.operating.pinion_torque
    t_light = design.operating.light_load_pinion_torque or 0.2 * t_nom
    with err_console.status("built-in LTCA") as status:
        ltca = generate_ltca(design, [t_light, t_nom, 1.1 * t_nom])
        (out / "ltca-reference.csv").write_text(dumps_csv(ltca), encoding="utf-8")
        status.update("mesh synthesis")
        single = synthesize(ltca, design, model="single", pinion_torque=t_nom)
        multi = synthesize(ltca, design, model="multi", pinion_torque=t_nom)
        light = synthesize(ltca, design, model="multi", pinion_torque=t_light)
        status.update("14-DOF model and modes")
        models = {
            "constant": build_model(design, constant_mesh(design)),
            "single-point": build_model(design, single.mean()),
            "multi-point": build_model(design, multi.mean()),
        }
        modal = {k: modes(m) for k, m in models.items()}
        static = static_equilibrium(models["multi-point"])
        status.update("frequency response")
        freqs = np.linspace(100.0, 5000.0, 491)
        frf = {k: frequency_response(models[k], freqs) for k in ("single-point", "multi-point")}
        comparison = compare_models(design, single.mean(), multi.mean(), freqs)
        speeds = np.linspace(0.0, 6000.0, 25) * 2 * np.pi / 60
        camp = campbell(models["multi-point"], speeds)
        status.update("plots")
        named = f"design '{design.name}'"
        at = f"built-in LTCA, {t_nom:g} N·m pinion torque"
        save_figure(mesh_parameters_figure(single, multi, title=f"Mesh parameters: {named}"),
                    out / "mesh-parameters.png")
        save_figure(
            frequency_response_figure(frf, [f"pair {p}" for p in multi.pairs],
                                      title=f"Frequency response (LTI): {named}", subtitle=at),
            out / "frequency-response.png",
        )
        save_figure(modes_figure(modal["multi-point"], title=f"Natural frequencies: {named}",
                                 subtitle=f"multi-point mesh, {at}"), out / "modes.png")
        save_figure(campbell_figure(camp, design.teeth.pinion, title=f"Campbell diagram: {named}",
                                    subtitle=f"multi-point mesh, {at}"), out / "campbell.png")
        for k, fr in frf.items():
            mean = single.mean() if k == "single-point" else multi.mean()
            (out / f"lti-{k}.csv").write_text(frequency_table_csv(fr, mean), encoding="utf-8")
        status.update("parameter study (embedded service: SQLite and the in-process pool)")
    study_rows, study_state = _torque_study(design, out)
    summary = {
        "design": design.name,
        "loaded_contact_ratio": {
            f"{t_light:g}": light.contact_ratio,
            f"{t_nom:g}": multi.contact_ratio,
        },
        "mean_mesh_stiffness_single_n_per_m": float(single.mean().total_stiffness),
        "mean_mesh_stiffness_multi_sum_n_per_m": float(multi.mean().total_stiffness),
        "static_mesh_force_n": float(static.total_mesh_force),
        "load_torque_nm": float(static.load_torque),
        "interfaces": mesh_rows(multi),
        "modes": {k: modes_payload(v, k) for k, v in modal.items()},
        "frf_peaks_hz": {
            k: _peaks(fr.mesh_frequencies_hz, np.abs(fr.angular_dte)) for k, fr in frf.items()
        },
        "single_vs_multi": {
            "max_angular_dte_difference": comparison.max_angular_dte_difference,
            "max_net_force_difference": comparison.max_net_force_difference,
            "stiffness_matrix_difference_relative": comparison.stiffness_difference_relative,
        },
        "study": {"state": study_state, "runs": study_rows},
        "elapsed_s": time.perf_counter() - start,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    if as_json:
        console.print_json(data=summary)
    else:
        _print(summary, modal)
    return summary


#: The demo's parameter study: the reference design's NLTV response at three pinion torques.
DEMO_STUDY = {
    "name": "demo: multi-point NLTV at three torques",
    "mesh": {"kind": "builtin", "model": "multi"},
    "analysis": {"kind": "nltv", "record_cycles": 8,
                 "sweep": {"start_hz": 500.0, "stop_hz": 4500.0, "n": 9,
                           "mode": "independent", "direction": "both"}},
    "space": {"kind": "list", "parameters": {"operating.pinion_torque": [50.0, 150.0, 300.0]}},
}


def _torque_study(design: Design, out: Path) -> tuple[list[dict[str, Any]], str]:
    """Run DEMO_STUDY through the embedded service path (database in out/study-db)."""
    from service.cli.worker import run_local_study
    from service.study_spec import StudySpec

    spec = StudySpec.model_validate(DEMO_STUDY)
    db = out / "study-db"
    if db.exists():
        shutil.rmtree(db)
    return run_local_study(spec, design, db, workers=2)


def _print(summary: dict[str, Any], modal: dict[str, Any]) -> None:
    from rich.table import Table

    cr = summary["loaded_contact_ratio"]
    console.print(
        f"[bold]{summary['design']}[/]: loaded contact ratio "
        + ", ".join(f"{v:.2f} at {k} N·m" for k, v in cr.items())
        + f"; static mesh force {summary['static_mesh_force_n']:.0f} N, "
        f"load torque {summary['load_torque_nm']:.1f} N·m",
        highlight=False,
    )
    table = Table(title="Multi-point interfaces (time-averaged)")
    for col in ("pair", "contact", "k̄ (N/m)", "F̄ (N)", "λ̄_pz (mm)", "λ̄_gz (mm)"):
        table.add_column(col, justify="right")
    for r in summary["interfaces"]:
        table.add_row(
            str(r["pair"]),
            f"{r['contact_fraction']:.2f}",
            f"{r['stiffness']:.3g}",
            f"{r['force']:.0f}",
            f"{r['lambda_pz'] * 1e3:.2f}",
            f"{r['lambda_gz'] * 1e3:.2f}",
        )
    console.print(table)
    table = Table(title="Natural frequencies (Hz) and mesh energy fraction")
    table.add_column("mode", justify="right")
    for k in modal:
        table.add_column(k, justify="right")
    n = len(next(iter(modal.values())).natural_frequencies_hz)
    for i in range(n):
        table.add_row(
            str(i),
            *(
                f"{m.natural_frequencies_hz[i]:.1f} ({m.mesh_energy_fraction[i]:.2f})"
                for m in modal.values()
            ),
        )
    console.print(table)
    for k, peaks in summary["frf_peaks_hz"].items():
        console.print(f"{k} DTE peaks: " + ", ".join(f"{p:.0f} Hz" for p in peaks), highlight=False)
    d = summary["single_vs_multi"]
    console.print(
        f"single vs multi: max DTE difference {d['max_angular_dte_difference']:.1%}, "
        f"net force {d['max_net_force_difference']:.1%}; "
        f"stiffness-matrix difference {d['stiffness_matrix_difference_relative']:.1%}",
        highlight=False,
    )
    from service.cli.worker import _print_table

    study = summary["study"]
    _print_table(study["runs"], f"{DEMO_STUDY['name']}: {study['state']}")
    console.print(f"done in {summary['elapsed_s']:.1f} s", highlight=False)
