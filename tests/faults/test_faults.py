"""The fault matrix of docs/reliability.md §5 against a real stack (PostgreSQL, Redis, the
API and two Celery workers, all started here): after each fault every run is done exactly
once, with the right point count, and no affected run loses more than 15 s."""

from __future__ import annotations

import pytest

from tests.faults.cases import MATRIX, MAX_ADDED_S, Baseline, Case, CaseResult, run_case
from tests.faults.stack import FaultStack

pytestmark = pytest.mark.e2e


def test_no_fault_baseline(baseline_run: tuple[CaseResult, Baseline]) -> None:
    """Without a fault the study completes, each run stored once, one attempt per run."""
    result, baseline = baseline_run
    print(f"\n{result.summary()}")
    assert not result.problems, "\n".join(result.problems)
    assert result.attempts == [1] * result.n_runs
    assert 0 < baseline.period_s < MAX_ADDED_S


@pytest.mark.parametrize("case", MATRIX, ids=[c.key for c in MATRIX])
def test_fault_is_recovered(case: Case, fault_stack: FaultStack, baseline: Baseline) -> None:
    """The study survives the fault: completed, every run succeeded once with all its points
    and chunks, no duplicated row, bounded attempts, at most 15 s lost per affected run."""
    result = run_case(fault_stack, baseline, case)
    print(f"\n{result.summary()}")
    assert not result.problems, (result.summary() + "\n" + "\n".join(result.problems)
                                 + "\n--- log lines about the affected runs ---\n"
                                 + fault_stack.lines_about(result.affected))
    assert result.lost == result.duplicated == 0
