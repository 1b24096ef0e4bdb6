"""Fixtures of the fault-injection suite: one stack for the module (its own PostgreSQL and
Redis on free ports, ``hypodyn serve``, two ``hypodyn worker``), and the no-fault baseline
study every case's time lost is measured against."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.faults.cases import Baseline, CaseResult, baseline_case
from tests.faults.stack import FaultStack


@pytest.fixture(scope="module")
def fault_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultStack]:
    with FaultStack.running(tmp_path_factory.mktemp("faults")) as stack:
        yield stack


@pytest.fixture(scope="module")
def baseline_run(fault_stack: FaultStack) -> tuple[CaseResult, Baseline]:
    """The study of the matrix without a fault (run once, first)."""
    return baseline_case(fault_stack)


@pytest.fixture(scope="module")
def baseline(baseline_run: tuple[CaseResult, Baseline]) -> Baseline:
    result, base = baseline_run
    if result.problems:
        pytest.fail("the no-fault baseline study failed: " + "; ".join(result.problems))
    return base
