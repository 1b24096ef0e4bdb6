"""Recovery from faults: the fault matrix of ``tests/faults`` (the same stack and the same case
functions) on a real PostgreSQL, Redis, ``hypodyn serve`` and two ``hypodyn worker``
processes that this script starts on free ports of 127.0.0.1, kills and restarts.

First a study without a fault (the baseline: its duration and the period at which a run makes
progress), then each fault on a fresh copy of the same study. Printed per fault: the runs it
hit, the runs lost (not succeeded) and duplicated (a row stored twice or a chunk committed
twice), the chunk computations repeated and discarded, the time each affected run lost
(median and max; the delay of its next progress after the fault beyond the baseline period,
``inf`` for a run that never moved again within ``--timeout``), the longest raw gap from the
fault to an affected run's next progress (the period not subtracted), attempts, and the study's
duration against the baseline; then each fault's problems and notes. The machine is shared:
compare numbers measured in one run.

Run from the repository root (needs PostgreSQL's binaries and redis-server; as root, the
``postgres`` OS user runs PostgreSQL)::

    python benchmarks/faults.py [--timeout 120] [--cases worker-sigkill,broker-flush]
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the harness lives in the test package

from tests.faults.cases import (  # noqa: E402
    MATRIX,
    MAX_ADDED_S,
    CaseResult,
    baseline_case,
    run_case,
)
from tests.faults.stack import FaultStack  # noqa: E402


def _s(value: float) -> str:
    return "-" if math.isnan(value) else ("inf" if math.isinf(value) else f"{value:.1f}")


def table(results: list[CaseResult]) -> str:
    """The recovery table, one line per fault."""
    head = (f"{'fault':<46} {'affected':>8} {'lost':>5} {'dup':>4} {'recomp':>6} "
            f"{'recovery med s':>14} {'max s':>6} {'gap max s':>9} {'attempts':>9} "
            f"{'study s':>8} "
            f"{'baseline s':>10}  ok")
    lines = [head, "-" * len(head)]
    for r in results:
        rec = r.recovery
        med, worst = (math.nan, math.nan) if rec is None else rec
        attempts = f"{min(r.attempts)}-{max(r.attempts)}" if r.attempts else "-"
        lines.append(f"{r.fault[:46]:<46} {len(r.affected):>8} {r.lost:>5} {r.duplicated:>4} "
                     f"{r.recomputed:>6} {_s(med):>14} {_s(worst):>6} {_s(r.max_gap):>9} "
                     f"{attempts:>9} "
                     f"{_s(r.study_s):>8} {_s(r.baseline_s):>10}  "
                     f"{'yes' if not r.problems else 'NO'}")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=120.0,
                        help="seconds a study may take after its fault (longer than the "
                             "test's 60 s, so that slow recoveries are measured, not cut)")
    parser.add_argument("--cases", default="",
                        help="comma-separated case keys (default: the whole matrix): "
                             + ", ".join(c.key for c in MATRIX))
    parser.add_argument("--keep-logs", action="store_true",
                        help="keep the services' logs (their folder is printed)")
    args = parser.parse_args()
    wanted = [k.strip() for k in args.cases.split(",") if k.strip()]
    unknown = sorted(set(wanted) - {c.key for c in MATRIX})
    if unknown:
        sys.exit(f"--cases: unknown {', '.join(unknown)}; known: "
                 + ", ".join(c.key for c in MATRIX))
    cases = [c for c in MATRIX if not wanted or c.key in wanted]
    for program in ("redis-server", "hypodyn"):
        if shutil.which(program) is None:
            sys.exit(f"{program} is not on PATH")

    tmp = Path(tempfile.mkdtemp(prefix="hypodyn-faults-bench-"))
    t0 = time.monotonic()
    results: list[CaseResult] = []
    try:
        with FaultStack.running(tmp) as stack:
            print(f"stack up in {time.monotonic() - t0:.1f} s (logs in {tmp})", flush=True)
            first, baseline = baseline_case(stack)
            results.append(first)
            print(first.summary(), flush=True)
            if first.problems:
                print("the baseline failed: " + "; ".join(first.problems))
                return 1
            for case in cases:
                result = run_case(stack, baseline, case, timeout=args.timeout)
                results.append(result)
                print(result.summary(), flush=True)
    finally:
        if not args.keep_logs:
            shutil.rmtree(tmp, ignore_errors=True)
    print()
    print(f"Fault matrix, {len(results) - 1} faults, {time.monotonic() - t0:.0f} s in all; "
          f"recovery = delay of an affected run's next progress beyond the baseline period "
          f"({baseline.period_s:.2f} s); bound {MAX_ADDED_S:g} s")
    print(table(results))
    for r in results:
        for line in r.problems:
            print(f"  {r.fault}: PROBLEM {line.splitlines()[0][:300]}")
        for line in r.notes:
            print(f"  {r.fault}: {line}")
    return 0 if all(not r.problems for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
