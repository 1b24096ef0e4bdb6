"""The fault matrix: each case submits a small study over the real HTTP API, injects one fault
mid-study, waits (bounded) for the study to end and returns a :class:`CaseResult`: what the
database holds, which runs the fault hit, what each of them lost, and every problem found.

The invariants checked after every fault (:func:`verify`): the study completed, every run
succeeded, each run's stored point count equals its ``points_total`` and ``chunks_done ==
chunks_total``, no row of ``run_points`` or ``tooth_histories`` is duplicated (grouped by their
natural keys), no chunk was committed twice, attempts are bounded, and every affected run lost
at most :data:`MAX_ADDED_S`.

**Time lost** by an affected run: the delay of its next progress (a chunk committed, or the
run ended) after the fault, beyond the period at which a run progresses without faults (the
median interval between two progress steps of a run in the no-fault baseline):
``added = t_next_progress - t_fault - baseline.period_s``, floored at 0. A run the fault left
stuck has lost ``inf``. The cases are the functions in :data:`MATRIX`; ``tests/faults`` runs
them as tests and ``benchmarks/faults.py`` as a table.
"""

from __future__ import annotations

import itertools
import math
import re
import signal
import statistics
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import httpx
import pytest

from tests.e2e.procs import free_port, serve
from tests.faults.stack import FaultStack, Progress, Sample, worker_pid

#: The issue's bound on the time a fault may cost an affected run, s.
MAX_ADDED_S = 15.0
#: How long a case waits for its study after the fault before reporting it stuck, s.
STUDY_TIMEOUT_S = 60.0
#: The matrix's study: runs × points, CHUNK_POINTS (4) points per chunk → 3 chunks per run,
#: each chunk about a second of computation on this machine.
N_RUNS = 4
N_POINTS = 12
RECORD_CYCLES = 48
#: The long chunk of the visibility-timeout case: one run of one chunk of 4 points, about 6 s
#: on an idle machine (4.3 s with 768 cycles, once too close to a 4 s timeout for Redis to
#: redeliver) and longer under load: well past VISIBILITY_TIMEOUT_S plus kombu's restore
#: interval (1 s).
LONG_RECORD_CYCLES = 1024
VISIBILITY_TIMEOUT_S = 2
#: Seconds PostgreSQL stays down after its crash: longer than a chunk, so that the chunks
#: in flight meet the outage at their commit (and their heartbeats fail).
DATABASE_DOWN_S = 4.0
#: Worker log lines: a delivery ("Task NAME[ID] received") and a job's outcome
#: (worker.jobs.run_job: "hypodyn.run_chunk {'run_id': ..., 'chunk': N} (attempt A): OUTCOME").
RECEIVED = re.compile(r"Task hypodyn\.run_chunk\[([0-9a-f-]+):(\d+):(\d+)\] received")
OUTCOME = re.compile(r"hypodyn\.run_chunk \{'run_id': '([0-9a-f-]+)', 'chunk': (\d+)\} "
                     r"\(attempt ([^)]*)\): (.+?)\s*$", re.MULTILINE)
#: Outcomes of a chunk that was computed to its end: committed, or computed and discarded.
COMMITTED = ("done", "succeeded")
DISCARDED = "skipped: lease lost"


def study_spec(*, n_runs: int = N_RUNS, n: int = N_POINTS,
               record_cycles: int = RECORD_CYCLES) -> dict[str, Any]:
    """An NLTV study of the reference design on the built-in LTCA mesh: ``n_runs`` runs (mesh
    damping and torque varied), ``n`` independent mesh frequencies each; never reused (every
    case submits the same study, and each must compute it under its fault)."""
    return {
        "name": "faults",
        "reuse": False,
        "mesh": {"kind": "builtin"},
        "analysis": {"kind": "nltv", "record_cycles": record_cycles,
                     "sweep": {"start_hz": 600.0, "stop_hz": 3000.0, "n": n,
                               "mode": "independent"}},
        "space": {"kind": "list", "parameters": {
            "damping.mesh_ratio": [0.03 + 0.005 * i for i in range(n_runs)],
            "operating.pinion_torque": [200.0 + 20.0 * i for i in range(n_runs)]}},
    }


@dataclass
class Baseline:
    """The no-fault study on the same stack: its duration and a run's progress period, s."""

    study_s: float
    period_s: float


@dataclass
class CaseResult:
    """What one fault did to its study."""

    fault: str
    study_id: str = ""
    n_runs: int = 0
    #: Runs the fault hit (ids), each one's time lost (s; inf: never progressed again) and
    #: the raw gap from the fault to its next progress (s, the period not subtracted).
    affected: list[str] = field(default_factory=list)
    added_s: dict[str, float] = field(default_factory=dict)
    gap_s: dict[str, float] = field(default_factory=dict)
    #: Runs that did not succeed, and runs with a duplicated row or a chunk committed twice.
    lost: int = 0
    duplicated: int = 0
    #: Chunks computed to their end more than once (the surplus computations were discarded).
    recomputed: int = 0
    study_s: float = math.inf
    baseline_s: float = math.nan
    attempts: list[int] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def recovery(self) -> tuple[float, float] | None:
        """(median, max) of the time lost per affected run, s; None if none was measured."""
        values = list(self.added_s.values())
        return (statistics.median(values), max(values)) if values else None

    @property
    def max_gap(self) -> float:
        """The longest gap from the fault to an affected run's next progress, s."""
        return max(self.gap_s.values(), default=math.nan)

    def summary(self) -> str:
        rec = self.recovery
        return (f"{self.fault}: study {self.study_s:.1f} s (baseline {self.baseline_s:.1f} s), "
                f"affected {len(self.affected)}, lost {self.lost}, duplicated "
                f"{self.duplicated}, recomputed {self.recomputed}, recovery "
                + ("-" if rec is None else f"median {rec[0]:.1f} s max {rec[1]:.1f} s "
                                           f"(gap to next progress max {self.max_gap:.1f} s)")
                + f", attempts {self.attempts}"
                + (f"; notes: {'; '.join(self.notes)}" if self.notes else ""))


# --------------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------------


def verify(stack: FaultStack, result: CaseResult, *, attempts_allowed: int) -> None:
    """Fill ``result``'s counts from the database, the API and the worker logs, and add a
    problem for every broken invariant."""
    with stack.connect() as conn:
        runs = conn.execute(
            "SELECT r.id, r.index, r.state, r.attempts, r.chunks_done, r.chunks_total, "
            "r.points_done, r.points_total, r.error, "
            "(SELECT count(*) FROM run_points p WHERE p.run_id = r.id), "
            "(SELECT count(*) FROM tooth_histories h WHERE h.run_id = r.id) "
            "FROM runs r WHERE r.study_id = %s ORDER BY r.index", (result.study_id,)).fetchall()
        dup_points = conn.execute(
            "SELECT p.run_id, p.direction, p.point_index, count(*) FROM run_points p "
            "JOIN runs r ON r.id = p.run_id WHERE r.study_id = %s "
            "GROUP BY p.run_id, p.direction, p.point_index HAVING count(*) > 1",
            (result.study_id,)).fetchall()
        dup_histories = conn.execute(
            "SELECT h.run_id, h.direction, h.point_index, h.pair, count(*) FROM tooth_histories h"
            " JOIN runs r ON r.id = h.run_id WHERE r.study_id = %s "
            "GROUP BY h.run_id, h.direction, h.point_index, h.pair HAVING count(*) > 1",
            (result.study_id,)).fetchall()
        state = conn.execute("SELECT state FROM studies WHERE id = %s",
                             (result.study_id,)).fetchone()
    problems = result.problems
    result.n_runs = len(runs)
    result.attempts = [int(r[3]) for r in runs]
    if state is None or state[0] != "completed":
        problems.append(f"study is {state[0] if state else 'missing'}, not completed")
    if len(runs) == 0:
        problems.append("the study has no runs")
    duplicated: set[str] = {str(r[0]) for r in dup_points} | {str(r[0]) for r in dup_histories}
    if dup_points:
        problems.append(f"duplicated run_points rows: {dup_points[:5]}")
    if dup_histories:
        problems.append(f"duplicated tooth_histories rows: {dup_histories[:5]}")
    for (_run_id, index, run_state, attempts, chunks_done, chunks_total, points_done,
         points_total, error, n_points, n_histories) in runs:
        where = f"run #{index}"
        if run_state != "succeeded":
            result.lost += 1
            problems.append(f"{where} is {run_state} (chunks {chunks_done}/{chunks_total}, "
                            f"attempts {attempts}){': ' + error[:300] if error else ''}")
            continue
        if n_points != points_total or points_done != points_total:
            problems.append(f"{where}: {n_points} stored points, points_done {points_done}, "
                            f"points_total {points_total}")
        if chunks_done != chunks_total:
            problems.append(f"{where}: chunks_done {chunks_done} != chunks_total {chunks_total}")
        if n_histories == 0:
            problems.append(f"{where}: no tooth histories stored")
        if not 1 <= attempts <= attempts_allowed:
            problems.append(f"{where}: {attempts} attempts (at most {attempts_allowed} allowed)")

    # The worker logs: each chunk committed exactly once, and how many were computed twice.
    ids = {str(r[0]) for r in runs}
    outcomes = [(m[0], int(m[1]), m[3]) for m in OUTCOME.findall(stack.worker_logs())
                if m[0] in ids]
    if runs and not outcomes:
        problems.append("no outcome line of hypodyn.run_chunk in the worker logs (did the "
                        "log format of worker.jobs.run_job change?)")
    committed = Counter((r, c) for r, c, o in outcomes if o in COMMITTED)
    computed = Counter((r, c) for r, c, o in outcomes if o in COMMITTED or o == DISCARDED)
    twice = sorted(k for k, n in committed.items() if n > 1)
    if twice:
        problems.append(f"chunks committed more than once: {twice[:5]}")
        duplicated |= {r for r, _ in twice}
    result.recomputed = sum(n - 1 for n in computed.values() if n > 1)
    result.duplicated = len(duplicated)

    # And the API says the same.
    study = stack.study(result.study_id)
    p = study["progress"]
    if p["succeeded"] != len(runs) or p["points_done"] != p["points_total"] or (
            p["chunks_done"] != p["chunks_total"]):
        problems.append(f"GET /studies/{result.study_id}: state {study['state']}, progress {p}")


def measure(result: CaseResult, progress: Progress, baseline: Baseline, t_fault: float,
            *, bound: float = MAX_ADDED_S) -> None:
    """The time each affected run lost after the fault at ``t_fault`` (module docstring); a
    problem for every run over ``bound``."""
    for run_id in result.affected:
        t_next = progress.next_progress(run_id, t_fault)
        gap = math.inf if t_next is None else t_next - t_fault
        added = max(0.0, gap - baseline.period_s)
        result.gap_s[run_id], result.added_s[run_id] = gap, added
        if added > bound:
            index = _index(progress, run_id)
            result.problems.append(
                f"run #{index} lost {added:.1f} s after the fault (more than {bound:g} s)"
                if math.isfinite(added) else f"run #{index} never progressed after the fault")


def _index(progress: Progress, run_id: str) -> int | str:
    sample = progress.latest()
    run = sample.runs.get(run_id) if sample else None
    return run.index if run else run_id


def conclude(stack: FaultStack, baseline: Baseline, result: CaseResult, progress: Progress,
             t_submit: float, t_fault: float, *, attempts_allowed: int,
             timeout: float = STUDY_TIMEOUT_S) -> CaseResult:
    """Wait (bounded) for the study to end, then :func:`verify` and :func:`measure`."""
    end = progress.until_terminal(max(0.0, t_fault + timeout - time.monotonic()))
    result.baseline_s = baseline.study_s
    if end is None:
        result.problems.append(f"study still not terminal {timeout:g} s after the fault: "
                               + _describe_runs(progress.latest()))
    else:
        result.study_s = end.t - t_submit
    verify(stack, result, attempts_allowed=attempts_allowed)
    measure(result, progress, baseline, t_fault)
    return result


def _describe_runs(sample: Sample | None) -> str:
    if sample is None:
        return "no sample"
    return ", ".join(f"#{r.index} {r.state} {r.chunks_done}/{r.chunks_total} a{r.attempts}"
                     f"{' leased' if r.lease else ''}"
                     for r in sorted(sample.runs.values(), key=lambda r: r.index))


# --------------------------------------------------------------------------------------------
# Moments to strike
# --------------------------------------------------------------------------------------------


def fresh_lease(progress: Progress, stack: FaultStack, *, slot: int | None = None,
                min_chunk: int = 1, timeout: float = 60.0) -> tuple[str, int]:
    """Wait until a chunk ≥ ``min_chunk`` of some run has *just* been claimed (a lease not
    seen in the sample before), by a pool process of worker ``slot`` if given: (run id, pid
    of the pool process computing it). Striking right then lands the fault mid-chunk."""
    seen: set[str] = set()

    def ready(sample: Sample) -> tuple[str, int] | None:
        found = None
        for run_id, run in sample.runs.items():
            if run.lease is None or run.lease in seen:
                continue
            seen.add(run.lease)
            pid = worker_pid(run.worker)
            if (found is None and run.chunks_done >= min_chunk and pid is not None
                    and (slot is None or stack.worker_slot_of(pid) == slot)):
                found = (run_id, pid)
        return found

    first = progress.wait("a first sample", lambda s: s, 30.0, stack)
    seen |= {r.lease for r in first.runs.values() if r.lease}
    return progress.wait(f"a chunk >= {min_chunk} just claimed"
                         + (f" by worker {slot}" if slot else ""), ready, timeout, stack)


def mid_study(progress: Progress, stack: FaultStack, fraction: float = 0.3) -> Sample:
    """Wait until ``fraction`` of the study's chunks are done and a chunk was just claimed;
    the sample (strike right after)."""
    def ready(sample: Sample) -> Sample | None:
        done = sum(r.chunks_done for r in sample.runs.values())
        total = sum(r.chunks_total for r in sample.runs.values())
        return sample if total and done >= fraction * total else None

    progress.wait(f"{fraction:.0%} of the chunks done", ready, 60.0, stack)
    fresh_lease(progress, stack, min_chunk=0)
    sample = progress.latest()
    assert sample is not None
    return sample


def live_runs(sample: Sample) -> list[str]:
    return [run_id for run_id, run in sample.runs.items() if run.state in ("queued", "running")]


# --------------------------------------------------------------------------------------------
# The cases
# --------------------------------------------------------------------------------------------

#: A case: (stack, baseline, study timeout) → its result.
CaseFn = Callable[[FaultStack, Baseline, float], CaseResult]


def baseline_case(stack: FaultStack, timeout: float = 120.0) -> tuple[CaseResult, Baseline]:
    """The study without a fault: the reference time and each run's progress period."""
    result = CaseResult("none (baseline)")
    result.study_id, t_submit = stack.submit(study_spec(), f"baseline-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        end = progress.until_terminal(timeout)
        periods: list[float] = []
        if end is not None:
            for run_id in end.runs:
                times = [t_submit, *progress.commit_times(run_id)]
                periods += [b - a for a, b in itertools.pairwise(times)]
        study_s = math.inf if end is None else end.t - t_submit
        baseline = Baseline(study_s=study_s,
                            period_s=statistics.median(periods) if periods else 0.0)
        result.study_s, result.baseline_s = study_s, study_s
        if end is None:
            result.problems.append(f"baseline study not terminal after {timeout:g} s: "
                                   + _describe_runs(progress.latest()))
        verify(stack, result, attempts_allowed=1)
    result.notes.append(f"progress period {baseline.period_s:.2f} s")
    return result, baseline


def worker_sigkill(stack: FaultStack, baseline: Baseline, timeout: float) -> CaseResult:
    """1. SIGKILL of a whole worker (its process group: the worker and its pool) mid-chunk;
    a supervisor restarts it at once."""
    result = CaseResult("SIGKILL worker")
    result.study_id, t_submit = stack.submit(study_spec(), f"kill-worker-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        run_id, _ = fresh_lease(progress, stack, slot=1)
        t_fault = stack.kill_worker(1, signal.SIGKILL)
        result.affected = [run_id]
        stack.start_worker(1)
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=2, timeout=timeout)


def pool_child_sigkill(stack: FaultStack, baseline: Baseline, timeout: float) -> CaseResult:
    """2. SIGKILL of the pool process computing a chunk (as the OOM killer would)."""
    import os

    result = CaseResult("SIGKILL pool child")
    result.study_id, t_submit = stack.submit(study_spec(), f"kill-child-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        run_id, pid = fresh_lease(progress, stack)
        t_fault = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        result.affected = [run_id]
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=2, timeout=timeout)


def worker_sigterm(stack: FaultStack, baseline: Baseline, timeout: float) -> CaseResult:
    """3. SIGTERM of a worker mid-chunk (a deploy or a scale-down): its warm shutdown ends
    the chunk; the worker is started again after it exited."""
    result = CaseResult("SIGTERM worker")
    result.study_id, t_submit = stack.submit(study_spec(), f"term-worker-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        run_id, _ = fresh_lease(progress, stack, slot=1)
        t_fault = stack.kill_worker(1, signal.SIGTERM)  # returns once it has exited
        result.notes.append(f"warm shutdown took {time.monotonic() - t_fault:.1f} s")
        result.affected = [run_id]
        stack.start_worker(1)
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=1, timeout=timeout)


def broker_flush(stack: FaultStack, baseline: Baseline, timeout: float) -> CaseResult:
    """4. FLUSHALL of the broker mid-study: every queued and unacknowledged message is gone."""
    result = CaseResult("broker FLUSHALL mid-study")
    result.study_id, t_submit = stack.submit(study_spec(), f"flush-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        sample = mid_study(progress, stack)
        with stack.broker.client() as client:
            t_fault = time.monotonic()
            client.flushall()
        result.affected = live_runs(sample)
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=1, timeout=timeout)


def broker_flush_before_claim(stack: FaultStack, baseline: Baseline, timeout: float
                              ) -> CaseResult:
    """5. The study's messages are lost before any claim: the workers are stopped, the
    study is submitted (its messages reach Redis), FLUSHALL, the workers start again. Time
    lost counts from the moment both workers are ready."""
    result = CaseResult("broker FLUSHALL before any claim")
    for slot in list(stack.workers):
        stack.kill_worker(slot, signal.SIGTERM)
    result.study_id, t_submit = stack.submit(study_spec(), f"flush-early-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        with stack.broker.client() as client:
            stack.wait("the study's messages in Redis",
                       lambda: True if client.llen("sweeps") >= N_RUNS else None, 30.0)
            client.flushall()
        sample = progress.wait("a sample after the flush", lambda s: s, 30.0, stack)
        if any(r.lease or r.chunks_done or r.attempts for r in sample.runs.values()):
            result.problems.append("a run was claimed before the flush: the fault did not land")
        result.affected = live_runs(sample)
        started = [stack.start_worker(slot) for slot in (1, 2)]
        t_fault = stack.wait_ready(started)
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=1, timeout=timeout)


def broker_restart(stack: FaultStack, baseline: Baseline, timeout: float) -> CaseResult:
    """6. kill -9 of Redis mid-study and a restart on the same port (append-only file on)."""
    result = CaseResult("broker kill -9 + restart (AOF)")
    result.study_id, t_submit = stack.submit(study_spec(), f"redis-restart-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        sample = mid_study(progress, stack)
        t_fault = stack.broker.kill()
        down = stack.broker.start(appendonly=True)
        result.notes.append(f"Redis down {time.monotonic() - t_fault:.1f} s "
                            f"(restart {down:.1f} s)")
        result.affected = live_runs(sample)
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=1, timeout=timeout)


def broker_restart_without_persistence(stack: FaultStack, baseline: Baseline, timeout: float
                                       ) -> CaseResult:
    """6b. kill -9 of Redis mid-study and a restart without persistence (no append-only
    file): it comes back empty, every queued and unacknowledged message is gone."""
    result = CaseResult("broker kill -9 + restart empty (no AOF)")
    result.study_id, t_submit = stack.submit(study_spec(), f"redis-empty-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        sample = mid_study(progress, stack)
        t_fault = stack.broker.kill()
        down = stack.broker.start(appendonly=False)
        with stack.broker.client() as client:
            messages = int(client.llen("sweeps")) + int(client.hlen("unacked"))
        result.notes.append(f"Redis down {time.monotonic() - t_fault:.1f} s "
                            f"(restart {down:.1f} s), {messages} messages after the restart")
        result.affected = live_runs(sample)
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=1, timeout=timeout)


def database_crash(stack: FaultStack, baseline: Baseline, timeout: float) -> CaseResult:
    """7. PostgreSQL crashes mid-study (``pg_ctl stop -m immediate``) and starts again
    :data:`DATABASE_DOWN_S` later; an outage is nobody's fault and costs no attempt."""
    result = CaseResult("database crash + restart")
    result.study_id, t_submit = stack.submit(study_spec(), f"pg-crash-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        sample = mid_study(progress, stack)
        t_fault = stack.pg.crash()
        time.sleep(DATABASE_DOWN_S)  # long enough for the chunks in flight to meet it
        up = stack.pg.start()
        result.notes.append(f"database down {time.monotonic() - t_fault:.1f} s "
                            f"(restart with crash recovery {up:.1f} s)")
        result.affected = live_runs(sample)
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=1, timeout=timeout)


def api_kill_before_dispatch(stack: FaultStack, baseline: Baseline, timeout: float
                             ) -> CaseResult:
    """8. The API dies between the commit and the dispatch: a second API whose broker is
    unreachable (a closed port) commits the study, answers 201, cannot send its messages,
    and is SIGKILLed right after the 201. The workers' reaper must send the outbox rows."""
    result = CaseResult("API SIGKILL between commit and dispatch")
    env = {**stack.env, "HYPODYN_BROKER_URL": f"redis://127.0.0.1:{free_port()}/0"}
    name = stack._name("api-nobroker")
    url = serve(stack.services, name, env, stack.tmp)
    (api,) = [s for s in stack.services.started if s.name == name]
    result.study_id, t_submit = stack.submit(study_spec(), f"api-kill-{time.time_ns()}", url)
    t_fault = stack.services.kill(api, signal.SIGKILL)
    with stack.connect() as conn:
        unsent = conn.execute(
            "SELECT count(*) FROM outbox o JOIN runs r ON o.payload->>'run_id' = r.id::text "
            "WHERE r.study_id = %s AND o.dispatched_at IS NULL",
            (result.study_id,)).fetchone()
    n_unsent = int(unsent[0]) if unsent else 0
    result.notes.append(f"{n_unsent} outbox rows unsent at the kill")
    if n_unsent == 0:
        result.problems.append("no outbox row was left unsent: the fault did not land")
    with Progress(stack.database_url, result.study_id) as progress:
        progress.wait("a first sample", lambda s: s, 30.0, stack)
        sample = progress.latest()
        assert sample is not None
        result.affected = list(sample.runs)
        return conclude(stack, baseline, result, progress, t_submit, t_fault,
                        attempts_allowed=1, timeout=timeout)


def long_chunk(stack: FaultStack, baseline: Baseline, timeout: float) -> CaseResult:
    """9. A chunk longer than the visibility timeout (workers with
    ``HYPODYN_VISIBILITY_TIMEOUT_S=2``, one run of one chunk of about 6 s or more, so that the
    other worker is idle): Redis redelivers the message while the first worker still computes; the
    chunk must still be computed once and committed once, at no extra attempt."""
    result = CaseResult(f"chunk longer than the visibility timeout ({VISIBILITY_TIMEOUT_S} s)")
    stack.restart_workers({"HYPODYN_VISIBILITY_TIMEOUT_S": str(VISIBILITY_TIMEOUT_S)})
    spec = study_spec(n_runs=1, n=4, record_cycles=LONG_RECORD_CYCLES)
    result.study_id, t_submit = stack.submit(spec, f"long-chunk-{time.time_ns()}")
    with Progress(stack.database_url, result.study_id) as progress:
        end = progress.until_terminal(timeout + 30.0)
        result.baseline_s = math.nan
        if end is None:
            result.problems.append(f"study still not terminal {timeout + 30:g} s after the "
                                   "submission: " + _describe_runs(progress.latest()))
        else:
            result.study_s = end.t - t_submit
        result.affected = list((progress.latest() or Sample(0, "", {})).runs)
        verify(stack, result, attempts_allowed=1)
        deliveries = Counter((m[0], int(m[1])) for m in RECEIVED.findall(stack.worker_logs())
                             if m[0] in result.affected)
        again = sum(n - 1 for n in deliveries.values())
        result.notes.append(f"{again} redeliveries of {len(deliveries)} chunks")
        if again == 0:
            result.problems.append("Redis never redelivered a chunk: the fault did not land")
        if result.recomputed:
            result.problems.append(f"{result.recomputed} chunk computations were repeated "
                                   "and discarded: not computed exactly once")
        times = [t_submit, *progress.commit_times(result.affected[0])] if result.affected else []
        result.notes.append("chunk periods " + ", ".join(
            f"{b - a:.1f}" for a, b in itertools.pairwise(times)) + " s")
    return result


def duplicate_message(stack: FaultStack, baseline: Baseline, timeout: float) -> CaseResult:
    """10. A message delivered twice: while a chunk is computed, a copy of its message (the
    same task id, as a re-sent outbox row would be) is published and moved to the head of
    the queue, so the next free worker takes it at once. Nothing may be computed twice."""
    from service.settings import Settings
    from worker.celery_app import make_celery

    result = CaseResult("message delivered twice")
    result.study_id, t_submit = stack.submit(study_spec(), f"duplicate-{time.time_ns()}")
    app = make_celery(Settings(broker_url=stack.broker.url), set_as_current=False)
    with Progress(stack.database_url, result.study_id) as progress:
        run_id, _ = fresh_lease(progress, stack)
        with stack.connect() as conn:
            row = conn.execute("SELECT chunks_done, generation, lease FROM runs WHERE id = %s",
                               (run_id,)).fetchone()
        assert row is not None
        chunk, generation, lease = int(row[0]), int(row[1]), row[2]
        task_id = f"{run_id}:{chunk}:{generation}"
        app.send_task("hypodyn.run_chunk", kwargs={"run_id": run_id, "chunk": chunk},
                      task_id=task_id, queue="sweeps")
        with stack.broker.client() as client:
            copy = client.lpop("sweeps")  # the newest message: ours (LPUSH, BRPOP at the right)
            if isinstance(copy, bytes):
                client.rpush("sweeps", copy)  # to the head of the queue
        t_fault = time.monotonic()
        result.notes.append(f"copy of {task_id} sent while "
                            + ("leased" if lease else "no longer leased"))
        result.affected = [run_id]
        out = conclude(stack, baseline, result, progress, t_submit, t_fault,
                       attempts_allowed=1, timeout=timeout)
    app.close()
    logs = stack.worker_logs()
    received = [m for m in RECEIVED.findall(logs) if m[0] == run_id and int(m[1]) == chunk]
    outcomes = [m[3] for m in OUTCOME.findall(logs) if m[0] == run_id and int(m[1]) == chunk]
    out.notes.append(f"chunk {chunk} received {len(received)} times, outcomes {outcomes}")
    if len(received) < 2:
        out.problems.append("the copy was never delivered: the fault did not land")
    if out.recomputed:
        out.problems.append(f"{out.recomputed} chunk computations were repeated and "
                            "discarded: not computed exactly once")
    return out


@dataclass(frozen=True)
class Case:
    """A case of the matrix: a short key (test id, benchmark row) and its function."""

    key: str
    run: CaseFn


#: The fault matrix, in the order the suite and the benchmark run it (the visibility-timeout
#: case last but one: it restarts the workers twice).
MATRIX: tuple[Case, ...] = (
    Case("worker-sigkill", worker_sigkill),
    Case("pool-child-sigkill", pool_child_sigkill),
    Case("worker-sigterm", worker_sigterm),
    Case("broker-flush", broker_flush),
    Case("broker-flush-before-claim", broker_flush_before_claim),
    Case("broker-restart", broker_restart),
    Case("broker-restart-empty", broker_restart_without_persistence),
    Case("database-crash", database_crash),
    Case("api-kill-before-dispatch", api_kill_before_dispatch),
    Case("duplicate-message", duplicate_message),
    Case("long-chunk", long_chunk),
)


def run_case(stack: FaultStack, baseline: Baseline, case: Case,
             timeout: float = STUDY_TIMEOUT_S) -> CaseResult:
    """Restore the stack, cancel any leftover study, and run ``case``."""
    stack.restore()
    stack.cancel_live_studies()
    try:
        return case.run(stack, baseline, timeout)
    except (AssertionError, httpx.HTTPError, OSError, pytest.fail.Exception) as exc:
        # a bounded wait that ran out (pytest.fail's exception is not an Exception)
        failed = CaseResult(case.key)
        failed.problems.append(f"the case could not run: {type(exc).__name__}: {exc}")
        return failed
