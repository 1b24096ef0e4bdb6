"""Study specifications of the tests: small NLTV studies of the reference design and the
modes-only base spec of the study-spec tests, and the type of the ``submit`` fixture."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Any

#: ``submit(settings, spec, dispatch=True, key=None)`` → the committed study's id.
Submit = Callable[..., uuid.UUID]

#: The smallest study: the constant mesh, modes only, no space (one run of the design).
MODES: dict[str, Any] = {"mesh": {"kind": "constant"}, "analysis": {"kind": "modes"}}


def spec(space: dict[str, Any] | None = None, **parts: Any) -> dict[str, Any]:
    """:data:`MODES` with ``parts`` replaced and, if given, the ``space``."""
    out: dict[str, Any] = {**MODES, **parts}
    if space is not None:
        out["space"] = space
    return out


def nltv_spec(*, n_runs: int = 8, n: int = 4, mode: str = "independent",
              direction: str = "both", mesh: str = "builtin", record_cycles: int = 8,
              start_hz: float = 600.0, stop_hz: float = 3000.0) -> dict[str, Any]:
    """An NLTV study of ``n_runs`` runs (a list space over damping and torque) of ``n`` points."""
    return {
        "name": "worker-test",
        "mesh": {"kind": mesh},
        "analysis": {"kind": "nltv", "record_cycles": record_cycles,
                     "sweep": {"start_hz": start_hz, "stop_hz": stop_hz, "n": n, "mode": mode,
                               "direction": direction}},
        "space": {"kind": "list", "parameters": {
            "damping.mesh_ratio": [0.03 + 0.005 * i for i in range(n_runs)],
            "operating.pinion_torque": [200.0 + 20.0 * i for i in range(n_runs)]}},
    }


def torque_study_spec(torques: tuple[float, ...] = (200.0, 400.0), n: int = 2,
                      record_cycles: int = 8) -> dict[str, Any]:
    """An NLTV study of the reference design at several torques (nothing else varied), built-in
    LTCA multi-point mesh, ``n`` mesh frequencies from 500 to 1750 Hz: durability's input."""
    return {
        "name": "torques", "mesh": {"kind": "builtin"},
        "analysis": {"kind": "nltv", "record_cycles": record_cycles,
                     "sweep": {"start_hz": 500.0, "stop_hz": 1750.0, "n": n}},
        "space": {"kind": "list", "parameters": {"operating.pinion_torque": list(torques)}},
    }
