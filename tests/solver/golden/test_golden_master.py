"""The golden master: the reference design's numbers, stage by stage, as recorded in
``tests/solver/golden/reference.json`` (see :mod:`tests.solver.golden.compute`). A refactor
that moves any of them fails here, naming each value that moved.

Tolerances (relative, with an absolute floor for values that are zero in exact arithmetic):

* statics, mesh synthesis, modes, LTI: 1e-9 — these are direct linear algebra, and only the
  rounding of another BLAS or NumPy build may move them;
* NLTV: 1e-6 — fixed-step RK4 plus shooting, deterministic on one machine; a different
  LAPACK moves the shooting's Newton steps by rounding, and the converged orbit by far less
  than the Poincaré tolerance (1e-6 of the static state);
* labels, statuses, regimes, periods, cycle counts, pair labels and sample counts: exact.
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest

from tests.solver.golden.compute import REFERENCE, compute

pytestmark = pytest.mark.physics

#: (relative tolerance, absolute floor) per top-level section.
TOLERANCES: dict[str, tuple[float, float]] = {
    "static": (1e-9, 1e-9), "mesh": (1e-9, 1e-15), "modes": (1e-9, 1e-6),
    "lti": (1e-9, 1e-18), "nltv_multi": (1e-6, 1e-12),
    "nltv_continuation": (1e-6, 1e-12), "nltv_continuation_jumps": (0.0, 0.0),
    "nltv_continuation_hysteresis_hz": (0.0, 0.0), "design": (0.0, 0.0),
}


def _differences(path: str, want: Any, got: Any, rel: float, floor: float) -> list[str]:
    if isinstance(want, dict):
        if not isinstance(got, dict) or set(want) != set(got):
            return [f"{path}: keys {sorted(got) if isinstance(got, dict) else got!r} "
                    f"!= {sorted(want)}"]
        return [d for k in want for d in _differences(f"{path}.{k}", want[k], got[k], rel, floor)]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{path}: {got!r} != {want!r}"]
        return [d for i, (w, g) in enumerate(zip(want, got, strict=True))
                for d in _differences(f"{path}[{i}]", w, g, rel, floor)]
    if isinstance(want, float) and isinstance(got, float | int) and not isinstance(got, bool):
        if math.isclose(got, want, rel_tol=rel, abs_tol=floor):
            return []
        return [f"{path}: {got!r} != {want!r} (relative {abs(got - want) / abs(want):.2e})"
                if want else f"{path}: {got!r} != 0"]
    return [] if got == want else [f"{path}: {got!r} != {want!r}"]


@pytest.fixture(scope="module")
def results() -> dict[str, Any]:
    return compute()


@pytest.fixture(scope="module")
def recorded() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(REFERENCE.read_text(encoding="utf-8"))
    return data


@pytest.mark.parametrize("section", sorted(TOLERANCES))
def test_the_reference_design_gives_the_recorded_numbers(
        section: str, results: dict[str, Any], recorded: dict[str, Any]) -> None:
    rel, floor = TOLERANCES[section]
    moved = _differences(section, recorded[section], results[section], rel, floor)
    assert not moved, f"{len(moved)} golden values moved:\n" + "\n".join(moved[:40])


def test_every_recorded_section_is_compared(recorded: dict[str, Any]) -> None:
    assert set(recorded) == set(TOLERANCES)


def test_the_comparison_catches_a_moved_number(recorded: dict[str, Any]) -> None:
    """The comparator itself: a relative change of 1e-8 in one natural frequency is caught,
    one of 1e-11 is not; a changed status is caught."""
    modes = json.loads(json.dumps(recorded["modes"]))
    modes["multi"]["natural_frequencies_hz"][-1] *= 1 + 1e-8
    assert _differences("modes", recorded["modes"], modes, *TOLERANCES["modes"]) == [
        "modes.multi.natural_frequencies_hz[13]: "
        f"{modes['multi']['natural_frequencies_hz'][-1]!r} != "
        f"{recorded['modes']['multi']['natural_frequencies_hz'][-1]!r} (relative 1.00e-08)"]
    modes["multi"]["natural_frequencies_hz"][-1] = (
        recorded["modes"]["multi"]["natural_frequencies_hz"][-1] * (1 + 1e-11))
    assert _differences("modes", recorded["modes"], modes, *TOLERANCES["modes"]) == []
    points = json.loads(json.dumps(recorded["nltv_multi"]))
    points[0]["status"] = "non_periodic"
    assert _differences("nltv_multi", recorded["nltv_multi"], points, 1e-6, 0.0) == [
        "nltv_multi[0].status: 'non_periodic' != 'periodic'"]
