"""The API under load: study status and a 1,000-row results summary at 50 concurrent clients.

Starts a real ``hypodyn serve`` (embedded on SQLite by default, or on a PostgreSQL database
given by ``--database``, with ``--workers N`` server processes) on a free port, or talks to
one given by ``--url`` and ``--token``. Seeds a finished study whose results summary has
``--runs`` × ``--points`` rows (default 50 × 20 = 1,000) written directly with the ORM (no
computation: each row carries synthetic per-interface arrays of the size a real NLTV point
stores), then measures each scenario with ``--clients`` concurrent httpx clients, each
sending its next request as soon as the last one answered (a closed loop), ``--repeat``
times. Prints one table: requests, errors (connection resets, timeouts, non-2xx/304),
latency p50/p95/p99 (ms), throughput (req/s) and the mean response size (bytes on the wire).

    python benchmarks/api_load.py [--requests 2000] [--repeat 3]
    python benchmarks/api_load.py --database postgresql+psycopg://postgres@127.0.0.1/bench \\
        --broker redis://127.0.0.1:6379/15 --workers 2
    python benchmarks/api_load.py --url http://127.0.0.1:8000 --token T --study ID

The client runs on the same machine as the server (as the targets of issue 11 say), so it
takes its share of the CPUs; compare medians measured in one run.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

#: Interfaces of the synthetic per-point arrays (a real NLTV point of the reference design
#: stores about as many, ~1.4 kB of JSON per row).
N_INTERFACES = 8
#: Targets of issue 11 on a 2-core machine, client included.
TARGETS = {"status": (100.0, 400.0), "summary": (300.0, None)}
LOAD_BEFORE = " ".join(f"{x:.1f}" for x in os.getloadavg())


@dataclass
class Scenario:
    """One measured request kind: ``path`` (with query) and extra headers."""

    name: str
    path: str
    headers: dict[str, str] = field(default_factory=dict)


@dataclass
class Result:
    name: str
    latencies_s: list[float]
    wall_s: float
    errors: Counter[str]
    bytes_total: int

    @property
    def rate(self) -> float:
        return len(self.latencies_s) / self.wall_s if self.wall_s > 0 else 0.0

    def pct(self, q: float) -> float:
        """Latency quantile ``q`` (0..1), ms."""
        xs = sorted(self.latencies_s)
        if not xs:
            return float("nan")
        return 1e3 * xs[min(len(xs) - 1, int(q * len(xs)))]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --------------------------------------------------------------------------------------------
# Seeding
# --------------------------------------------------------------------------------------------


def _extra(run: int, point: int) -> dict[str, Any]:
    """Per-interface arrays and harmonics of the size an NLTV point stores."""
    base = 1000.0 + run + point
    return {
        "pairs": list(range(-3, N_INTERFACES - 3)),
        "interface_force_max": [base + 1.234567 * j for j in range(N_INTERFACES)],
        "interface_increment_rms": [0.0123456789 * (j + 1) for j in range(N_INTERFACES)],
        "interface_dynamic_factor": [1.0 + 0.0123456 * j for j in range(N_INTERFACES)],
        "interface_engaged_fraction": [0.123456789 * (j % 4) for j in range(N_INTERFACES)],
        "interface_separation_fraction": [0.0] * N_INTERFACES,
        "interface_regime": ["no_impact"] * N_INTERFACES,
        "force_harmonics": [base / (k + 1) for k in range(10)],
        "dte_mean": 1.23456789e-5, "force_min": 6543.21, "force_max": 7654.32,
    }


def seed(database: str, data_dir: Path, runs: int, points: int) -> tuple[str, str, int]:
    """Migrate ``database``, add a project with a token and a finished study of ``runs`` runs
    of ``points`` points each; (token, study id, rows)."""
    os.environ["HYPODYN_DATA_DIR"] = str(data_dir)
    from service import repository
    from service.auth import create_project, create_token
    from service.db.migrations import upgrade_database
    from service.db.models import Run, RunPoint, Study
    from service.db.session import write_session
    from service.settings import Settings
    from solver.reference import reference_design

    url = None if database.startswith("sqlite") else database
    settings = Settings(data_dir=data_dir, database_url=url, broker_url=None)
    upgrade_database(settings)
    with write_session(settings) as session:
        project = create_project(session=session, name=f"load-{uuid.uuid4().hex[:8]}")
        _, token = create_token(session=session, project=project, label="benchmark")
        design, _ = repository.get_or_create_design(session=session, project_id=project.id,
                                                    design=reference_design())
        study = Study(project_id=project.id, design_id=design.id, name="load", spec={},
                      state="completed", n_runs=runs)
        session.add(study)
        session.flush()
        for i in range(runs):
            run = Run(study_id=study.id, index=i, parameters={"backlash": 1e-4 * (i + 1)},
                      state="succeeded", points_total=points, points_done=points,
                      chunks_total=2, chunks_done=2)
            session.add(run)
            session.flush()
            session.add_all(RunPoint(
                run_id=run.id, direction="independent", point_index=k,
                mesh_frequency_hz=500.0 + 50.0 * k, status="periodic", period=1,
                dte_rms=1e-6 * (1 + 0.01 * k), dte_peak_to_peak=3e-6 * (1 + 0.01 * i),
                angular_dte_rms=1e-5, angular_dte_peak_to_peak=3e-5, mean_force=7000.0,
                dynamic_force_rms=500.0 + k, dynamic_force_peak_to_peak=1500.0 + i,
                dynamic_factor=1.2, max_pair_force=5000.0, regime="no_impact",
                separation_fraction=0.0, extra=_extra(i, k)) for k in range(points))
        study_id = str(study.id)
    from service.db.session import engine_for

    engine_for(settings).dispose()
    return token, study_id, runs * points


# --------------------------------------------------------------------------------------------
# The server
# --------------------------------------------------------------------------------------------


def start_server(port: int, env: dict[str, str], workers: int) -> subprocess.Popen[bytes]:
    # ``hypodyn serve`` under this interpreter (its packages, PYTHONPATH included)
    argv = [sys.executable, "-c", "from service.cli.main import app; app()", "serve",
            "--port", str(port), "--log-level", "warning"]
    if workers > 1:
        argv += ["--workers", str(workers)]
    log = open(env["HYPODYN_DATA_DIR"] + "/serve.log", "wb")
    proc = subprocess.Popen(argv, env=env, start_new_session=True, stdout=log,
                            stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            sys.exit(f"hypodyn serve exited with {proc.returncode}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    stop_server(proc)
    sys.exit("hypodyn serve did not answer /health within 60 s")


def stop_server(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


# --------------------------------------------------------------------------------------------
# The load
# --------------------------------------------------------------------------------------------


def _error_kind(exc: BaseException) -> str:
    if isinstance(exc, httpx.TimeoutException):
        return "timeout"
    if isinstance(exc, (httpx.RemoteProtocolError, httpx.ReadError, httpx.WriteError)):
        return "reset"
    if isinstance(exc, httpx.ConnectError):
        return "connect"
    return type(exc).__name__


async def _measure(base: str, token: str, scenario: Scenario, clients: int, requests: int,
                   timeout: float, max_seconds: float) -> Result:
    headers = {"Authorization": f"Bearer {token}", **scenario.headers}
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    latencies: list[float] = []
    errors: Counter[str] = Counter()
    sizes = [0]
    todo = [requests]
    async with httpx.AsyncClient(base_url=base, headers=headers, limits=limits,
                                 timeout=timeout) as client:
        async def one_client() -> None:
            while todo[0] > 0 and time.perf_counter() < stop:
                todo[0] -= 1
                t0 = time.perf_counter()
                try:
                    async with client.stream("GET", scenario.path) as resp:
                        async for chunk in resp.aiter_raw():
                            sizes[0] += len(chunk)
                    if resp.status_code >= 400:
                        errors[f"http {resp.status_code}"] += 1
                        continue
                except httpx.HTTPError as exc:
                    errors[_error_kind(exc)] += 1
                    continue
                latencies.append(time.perf_counter() - t0)

        warm = [client.get(scenario.path) for _ in range(min(clients, 20))]
        await asyncio.gather(*warm, return_exceptions=True)
        t0 = time.perf_counter()
        stop = t0 + max_seconds
        await asyncio.gather(*(one_client() for _ in range(clients)))
        wall = time.perf_counter() - t0
    return Result(scenario.name, latencies, wall, errors, sizes[0])


def scenarios(study_id: str, etag_status: str | None, etag_summary: str | None
              ) -> list[Scenario]:
    status = f"/api/v1/studies/{study_id}"
    summary = f"/api/v1/studies/{study_id}/points?limit=1000"
    out = [Scenario("status", status),
           Scenario("summary", summary, {"Accept-Encoding": "identity"}),
           Scenario("summary gzip", summary, {"Accept-Encoding": "gzip"}),
           Scenario("summary +extra", summary + "&include=extra",
                    {"Accept-Encoding": "identity"})]
    if etag_status:
        out.append(Scenario("status 304", status, {"If-None-Match": etag_status}))
    if etag_summary:
        out.append(Scenario("summary 304", summary, {"If-None-Match": etag_summary}))
    return out


def _median(results: list[Result], attr: str, *args: float) -> float:
    values = [float(getattr(r, attr)(*args) if args else getattr(r, attr)) for r in results]
    return statistics.median(values)


def report(by_name: dict[str, list[Result]], rows: int) -> None:
    print(f"\n{'scenario':<16}{'requests':>9}{'errors':>8}{'p50 ms':>9}{'p95 ms':>9}"
          f"{'p99 ms':>9}{'req/s':>8}{'bytes':>9}  target")
    for name, results in by_name.items():
        n = sum(len(r.latencies_s) for r in results)
        errors: Counter[str] = sum((r.errors for r in results), Counter())
        p95 = _median(results, "pct", 0.95)
        rate = _median(results, "rate")
        size = sum(r.bytes_total for r in results) / max(1, n + sum(errors.values()))
        target = ""
        key = name.split(" ")[0] if name in ("status", "summary") else None
        if key is not None:
            p95_max, rate_min = TARGETS[key]
            ok = p95 <= p95_max and (rate_min is None or rate >= rate_min)
            target = (f"p95 <= {p95_max:g} ms" + (f", >= {rate_min:g} req/s" if rate_min else "")
                      + (": met" if ok else ": NOT met"))
        print(f"{name:<16}{n:>9}{sum(errors.values()):>8}{_median(results, 'pct', 0.5):>9.1f}"
              f"{p95:>9.1f}{_median(results, 'pct', 0.99):>9.1f}{rate:>8.0f}{size:>9.0f}  "
              f"{target}")
        if errors:
            print(f"{'':<16}errors: {dict(errors)}")
    print(f"(medians over the repeats; summary rows: {rows}; load average before: "
          f"{LOAD_BEFORE})", flush=True)


async def _etags(base: str, token: str, study_id: str) -> tuple[str | None, str | None]:
    async with httpx.AsyncClient(base_url=base,
                                 headers={"Authorization": f"Bearer {token}"}) as client:
        a = await client.get(f"/api/v1/studies/{study_id}")
        b = await client.get(f"/api/v1/studies/{study_id}/points?limit=1000")
        if a.status_code != 200 or b.status_code != 200:
            sys.exit(f"the study does not answer: {a.status_code} {b.status_code} {a.text}")
        count = b.json()["count"]
        if count < 1000:
            print(f"warning: the summary has {count} rows, not 1,000")
        return a.headers.get("etag"), b.headers.get("etag")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", help="an already running server (with --token, --study)")
    parser.add_argument("--token")
    parser.add_argument("--study")
    parser.add_argument("--database", default="sqlite",
                        help="sqlite (embedded, a temporary file) or a PostgreSQL URL (its "
                             "tables are created; use an empty database)")
    parser.add_argument("--broker", help="Celery broker URL, needed with --workers > 1 "
                                         "(no task is sent)")
    parser.add_argument("--workers", type=int, default=1, help="server processes")
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--requests", type=int, default=2000, help="per scenario and repeat")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--points", type=int, default=20)
    parser.add_argument("--only", action="append", help="scenario names to run")
    parser.add_argument("--timeout", type=float, default=30.0, help="per request, s")
    parser.add_argument("--max-seconds", type=float, default=30.0,
                        help="a scenario sends no new request after this, s")
    args = parser.parse_args()

    signal.signal(signal.SIGTERM, lambda *_: sys.exit("terminated"))
    proc = None
    tmp = Path(tempfile.mkdtemp(prefix="hypodyn-load-"))
    try:
        if args.url:
            if not (args.token and args.study):
                parser.error("--url needs --token and --study")
            base, token, study_id, rows = args.url.rstrip("/"), args.token, args.study, 0
        else:
            t0 = time.perf_counter()
            token, study_id, rows = seed(args.database, tmp, args.runs, args.points)
            print(f"seeded {rows} summary rows ({args.runs} runs × {args.points} points) "
                  f"directly with the ORM, synthetic values, in {time.perf_counter() - t0:.1f} s",
                  flush=True)
            port = free_port()
            env = {k: v for k, v in os.environ.items() if not k.startswith("HYPODYN_")}
            env["HYPODYN_DATA_DIR"] = str(tmp)
            if not args.database.startswith("sqlite"):
                env["HYPODYN_DATABASE_URL"] = args.database
            if args.broker:
                env["HYPODYN_BROKER_URL"] = args.broker
            proc = start_server(port, env, args.workers)
            base = f"http://127.0.0.1:{port}"
            print(f"hypodyn serve on {base}: {args.database.split('://')[0]}, "
                  f"{args.workers} process(es)", flush=True)
        etag_status, etag_summary = asyncio.run(_etags(base, token, study_id))
        chosen = [s for s in scenarios(study_id, etag_status, etag_summary)
                  if not args.only or s.name in args.only]
        by_name: dict[str, list[Result]] = {s.name: [] for s in chosen}
        for k in range(args.repeat):
            for s in chosen:
                r = asyncio.run(_measure(base, token, s, args.clients, args.requests,
                                         args.timeout, args.max_seconds))
                by_name[s.name].append(r)
                print(f"  repeat {k + 1} {s.name}: {len(r.latencies_s)} ok, "
                      f"{sum(r.errors.values())} errors, p95 {r.pct(0.95):.0f} ms, "
                      f"{r.rate:.0f} req/s", flush=True)
        print(f"{args.clients} concurrent clients, {args.requests} requests per scenario, "
              f"{args.repeat} repeats")
        report(by_name, rows)
    finally:
        if proc is not None:
            stop_server(proc)
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
