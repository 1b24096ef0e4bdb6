"""The fault-injection stack: a PostgreSQL, a Redis, ``hypodyn serve`` (distributed mode) and
two ``hypodyn worker`` processes, all started by the test on free ports of 127.0.0.1 so that
it may kill any of them, and the instruments the fault cases read.

* :class:`PostgresCluster`: ``initdb`` into a temporary folder owned by the ``postgres`` OS user
  (PostgreSQL refuses to run as root: every command goes through ``runuser -u postgres``),
  started and crashed with ``pg_ctl``.
* :class:`RedisServer`: ``redis-server`` as a service of :class:`tests.e2e.procs.Services`,
  restartable on the same port and folder (its append-only file survives a kill -9).
* :class:`FaultStack`: the whole stack, with the project token, the reference design, the
  workers by slot, and the ways to kill, stop and restart each part.
* :class:`Progress`: a thread polling the database every :data:`SAMPLE_S` for a study's runs
  (state, chunks done, lease, attempts), so a case knows when a fault lands mid-chunk and when
  each run moved again after it.

Every process is in its own process group (:mod:`tests.e2e.procs`); :meth:`FaultStack.close`
stops them all and removes the PostgreSQL folder, whatever happened.
"""

from __future__ import annotations

import json
import os
import pwd
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import httpx
import psycopg
import redis

from tests.e2e.procs import (
    ROOT,
    Service,
    Services,
    create_tenant,
    free_port,
    hypodyn_env,
    serve,
)

T = TypeVar("T")

#: The reference design every case's study uses.
REFERENCE_DESIGN = ROOT / "solver" / "data" / "reference-design.json"
#: Points per chunk of every study (a setting of the API, which plans the chunks).
CHUNK_POINTS = 4
#: Settings of every process of the stack besides the database, the broker and the data
#: folder. The reliability timings (heartbeat, reaper, lost-message grace) are left at their
#: defaults on purpose: the suite proves the defaults.
COMMON_SETTINGS = {"HYPODYN_SWEEP_CHUNK_POINTS": str(CHUNK_POINTS)}
#: Bounded waits, s.
PG_START_TIMEOUT_S = 60.0
REDIS_START_TIMEOUT_S = 15.0
WORKER_START_TIMEOUT_S = 90.0
#: Period of the progress sampler, s (the resolution of every recovery time).
SAMPLE_S = 0.1
#: Seconds a worker gets for a warm shutdown before its group is killed.
WORKER_STOP_TIMEOUT_S = 60.0


def _postgres_bin(name: str) -> str:
    """The PostgreSQL program ``name``: the newest /usr/lib/postgresql/*/bin, else PATH."""
    for folder in sorted(Path("/usr/lib/postgresql").glob("*/bin"),
                         key=lambda p: int(p.parent.name) if p.parent.name.isdigit() else 0,
                         reverse=True):
        if (folder / name).is_file():
            return str(folder / name)
    found = shutil.which(name)
    if found is None:
        raise RuntimeError(f"PostgreSQL's {name} is not installed (apt-get install postgresql)")
    return found


def _as_postgres(argv: Sequence[str]) -> list[str]:
    """``argv`` run as the ``postgres`` OS user when we are root (PostgreSQL refuses root)."""
    return ["runuser", "-u", "postgres", "--", *argv] if os.geteuid() == 0 else list(argv)


# --------------------------------------------------------------------------------------------
# PostgreSQL and Redis of our own
# --------------------------------------------------------------------------------------------


@dataclass
class PostgresCluster:
    """A PostgreSQL server of its own: data folder, socket folder and log under ``root``
    (owned by the ``postgres`` user), listening on 127.0.0.1:``port`` with trust auth."""

    root: Path
    port: int

    @property
    def data(self) -> Path:
        return self.root / "data"

    @property
    def log(self) -> Path:
        return self.root / "postgres.log"

    @classmethod
    def create(cls) -> PostgresCluster:
        """``initdb`` a new cluster in a fresh folder (not started)."""
        root = Path(tempfile.mkdtemp(prefix="hypodyn-faults-pg-"))
        cluster = cls(root, free_port())
        if os.geteuid() == 0:
            user = pwd.getpwnam("postgres")
            os.chown(root, user.pw_uid, user.pw_gid)
        cluster._pg([_postgres_bin("initdb"), "-D", str(cluster.data), "-U", "postgres",
                     "--auth=trust", "-E", "UTF8", "--locale=C", "--no-sync"], timeout=120)
        with (cluster.data / "postgresql.conf").open("a") as conf:
            # A process crash loses nothing with fsync off (the OS keeps what was written);
            # only a machine crash would, and the suite never crashes the machine.
            conf.write(f"\nport = {cluster.port}\nlisten_addresses = '127.0.0.1'\n"
                       f"unix_socket_directories = '{root}'\nfsync = off\n"
                       "max_connections = 200\n")
        return cluster

    def _pg(self, argv: Sequence[str], timeout: float = 60.0, check: bool = True
            ) -> subprocess.CompletedProcess[str]:
        # output to a file, never a pipe: a daemonised postmaster could hold a pipe open
        with (self.root / "pg_ctl.out").open("a") as out:
            done = subprocess.run(_as_postgres(argv), stdout=out, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, text=True, timeout=timeout,
                                  check=False)
        if check and done.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} exited {done.returncode}:\n"
                               + (self.root / "pg_ctl.out").read_text()[-3000:]
                               + "\n--- postgres.log ---\n" + self.log_tail())
        return done

    def log_tail(self, chars: int = 3000) -> str:
        return self.log.read_text(errors="replace")[-chars:] if self.log.exists() else ""

    def start(self) -> float:
        """Start the server and wait until it accepts connections (after crash recovery);
        the seconds that took."""
        t0 = time.monotonic()
        self._pg([_postgres_bin("pg_ctl"), "-D", str(self.data), "-l", str(self.log), "-w",
                  "-t", str(int(PG_START_TIMEOUT_S)), "start"], timeout=PG_START_TIMEOUT_S + 10)
        return time.monotonic() - t0

    def crash(self) -> float:
        """``pg_ctl stop -m immediate``: every server process quits without a checkpoint, as
        in a crash; the monotonic time it was asked to."""
        t = time.monotonic()
        self._pg([_postgres_bin("pg_ctl"), "-D", str(self.data), "-m", "immediate", "-w",
                  "stop"])
        return t

    def running(self) -> bool:
        status = self._pg([_postgres_bin("pg_ctl"), "-D", str(self.data), "status"],
                          check=False)
        return status.returncode == 0

    def destroy(self) -> None:
        """Stop the server (fast shutdown, then immediate) and remove its folder."""
        try:
            if self.data.exists() and self.running():
                done = self._pg([_postgres_bin("pg_ctl"), "-D", str(self.data), "-m", "fast",
                                 "-w", "-t", "20", "stop"], check=False, timeout=30)
                if done.returncode != 0:
                    self._pg([_postgres_bin("pg_ctl"), "-D", str(self.data), "-m",
                              "immediate", "-w", "stop"], check=False)
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

    def url(self, database: str = "postgres") -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        """Create database ``name``; its URL."""
        with psycopg.connect(self.url(), autocommit=True, connect_timeout=5) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)


@dataclass
class RedisServer:
    """``redis-server`` on 127.0.0.1:``port`` with its files in ``folder``, a service of
    ``services``; restartable on the same port and folder."""

    services: Services
    folder: Path
    port: int
    appendonly: bool = True
    service: Service | None = None
    starts: int = 0

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self, appendonly: bool | None = None) -> float:
        """Start Redis (append-only file as ``appendonly``, or as before) and wait for its
        PING; the seconds that took."""
        if appendonly is not None:
            self.appendonly = appendonly
        self.starts += 1
        t0 = time.monotonic()
        name = "redis" if self.starts == 1 else f"redis-{self.starts}"
        self.service = self.services.start_command(name, [
            "redis-server", "--port", str(self.port), "--bind", "127.0.0.1",
            "--dir", str(self.folder), "--appendonly", "yes" if self.appendonly else "no",
            "--appendfsync", "everysec", "--save", "", "--maxmemory-policy", "noeviction",
            "--daemonize", "no"], os.environ, cwd=self.folder)
        self.services.wait(f"{name} to answer PING", self._pong, REDIS_START_TIMEOUT_S, 0.05)
        return time.monotonic() - t0

    def _pong(self) -> bool | None:
        client = redis.Redis.from_url(self.url, socket_connect_timeout=0.5, socket_timeout=1)
        try:
            return True if client.ping() else None
        except redis.exceptions.RedisError:
            return None
        finally:
            client.close()

    def kill(self) -> float:
        """kill -9 of the server; the monotonic time of the signal."""
        assert self.service is not None
        service, self.service = self.service, None
        return self.services.kill(service, signal.SIGKILL)

    @contextmanager
    def client(self) -> Iterator[redis.Redis]:
        client = redis.Redis.from_url(self.url, socket_connect_timeout=2, socket_timeout=5)
        try:
            yield client
        finally:
            client.close()


# --------------------------------------------------------------------------------------------
# The stack
# --------------------------------------------------------------------------------------------


@dataclass
class FaultStack:
    """PostgreSQL, Redis, the API and two workers (slots 1 and 2, one pool process each)."""

    tmp: Path
    services: Services
    pg: PostgresCluster
    broker: RedisServer
    database_url: str
    env: dict[str, str]
    url: str = ""
    token: str = ""
    design_id: str = ""
    api: Service | None = None
    workers: dict[int, Service] = field(default_factory=dict)
    #: Extra settings of the workers now running (e.g. a short visibility timeout).
    worker_settings: dict[str, str] = field(default_factory=dict)
    starts: dict[str, int] = field(default_factory=dict)

    # ---- life cycle ----------------------------------------------------------------------

    @classmethod
    @contextmanager
    def running(cls, tmp: Path) -> Iterator[FaultStack]:
        """The whole stack, up and ready, stopped and removed on exit."""
        tmp.mkdir(parents=True, exist_ok=True)
        pg = PostgresCluster.create()
        try:
            with Services(tmp) as services:
                pg.start()
                database_url = pg.create_database("hypodyn_faults")
                (tmp / "redis").mkdir(exist_ok=True)
                broker = RedisServer(services, tmp / "redis", free_port())
                broker.start(appendonly=True)
                env = hypodyn_env(HYPODYN_DATABASE_URL=database_url,
                                  HYPODYN_BROKER_URL=broker.url,
                                  HYPODYN_DATA_DIR=str(tmp / "data"), **COMMON_SETTINGS)
                stack = cls(tmp, services, pg, broker, database_url, env)
                stack.token = create_tenant(env, "faults")  # migrates the database too
                started = [stack.start_worker(slot) for slot in (1, 2)]
                stack.url = serve(services, stack._name("api"), env, tmp)
                stack.api = services.started[-1]
                stack.wait_ready(started)
                stack.design_id = stack.create_design()
                try:
                    yield stack
                except BaseException:
                    print(stack.logs())
                    raise
        finally:
            pg.destroy()

    def _name(self, base: str) -> str:
        """A fresh service name: ``base``, then ``base-2``, ``base-3`` … (log files)."""
        n = self.starts.get(base, 0) + 1
        self.starts[base] = n
        return base if n == 1 else f"{base}-{n}"

    def start_worker(self, slot: int, settings: Mapping[str, str] | None = None) -> Service:
        """Start ``hypodyn worker`` in ``slot`` (sweeps and mesh queues, one pool process),
        with the stack's environment plus ``settings``; not waited for (:meth:`wait_ready`)."""
        if settings is not None:
            self.worker_settings = dict(settings)
        name = self._name(f"worker{slot}")
        env = {**self.env, **self.worker_settings}
        service = self.services.start(name, [
            "worker", "--queues", "mesh,sweeps", "--concurrency", "1", "--loglevel", "INFO",
            "--hostname", f"{name}@%h"], env, cwd=self.tmp)
        self.workers[slot] = service
        return service

    def wait_ready(self, workers: Sequence[Service]) -> float:
        """Wait until each of ``workers`` logged ``ready.`` and has its pool process; the
        monotonic time they all were."""
        for worker in workers:
            self.services.wait_log(worker, " ready.", WORKER_START_TIMEOUT_S)
            self.services.wait(f"the pool process of {worker.name}",
                               _has_pool(worker), WORKER_START_TIMEOUT_S)
        return time.monotonic()

    def kill_worker(self, slot: int, sig: signal.Signals = signal.SIGKILL) -> float:
        """Stop the worker in ``slot`` and wait until all of it is gone: SIGKILL to its
        whole process group (the worker and its pool, as when a container is killed), or
        SIGTERM to the worker process alone (a warm shutdown, as an orchestrator asks for
        it); the monotonic time of the signal."""
        worker = self.workers.pop(slot)
        return self.services.kill(worker, sig, timeout=WORKER_STOP_TIMEOUT_S,
                                  group=sig == signal.SIGKILL)

    def restore(self) -> None:
        """Bring the stack back to its healthy shape: PostgreSQL and Redis up, both workers
        running with the default settings, every worker ready."""
        if not self.pg.running():
            self.pg.start()
        if self.broker.service is None or not self.broker.service.alive():
            self.broker.start(appendonly=True)
        if self.worker_settings:
            for slot in list(self.workers):
                self.kill_worker(slot, signal.SIGTERM)
            self.worker_settings = {}
        started = [self.start_worker(slot) for slot in (1, 2)
                   if slot not in self.workers or not self.workers[slot].alive()]
        self.wait_ready(started)

    def restart_workers(self, settings: Mapping[str, str]) -> float:
        """Replace both workers by workers with ``settings`` added; when they are ready."""
        for slot in list(self.workers):
            self.kill_worker(slot, signal.SIGTERM)
        started = [self.start_worker(slot, settings) for slot in (1, 2)]
        return self.wait_ready(started)

    def close(self) -> None:
        self.services.stop_all()

    # ---- the API -------------------------------------------------------------------------

    def http(self, url: str | None = None, timeout: float = 30.0) -> httpx.Client:
        return httpx.Client(base_url=url or self.url, timeout=timeout,
                            headers={"Authorization": f"Bearer {self.token}"})

    def create_design(self) -> str:
        with self.http() as http:
            response = http.post("/api/v1/designs", content=REFERENCE_DESIGN.read_bytes(),
                                 headers={"Content-Type": "application/json"})
        assert response.status_code in (200, 201), response.text
        design_id: str = response.json()["id"]
        return design_id

    def submit(self, spec: dict[str, Any], key: str, url: str | None = None
               ) -> tuple[str, float]:
        """POST the study over HTTP (with ``Idempotency-Key: key``); its id and the monotonic
        time of the 201."""
        with self.http(url) as http:
            response = http.post("/api/v1/studies", json={"design_id": self.design_id,
                                                          "spec": spec},
                                 headers={"Idempotency-Key": key})
        t = time.monotonic()
        assert response.status_code == 201, (response.status_code, response.text)
        study_id: str = response.json()["id"]
        return study_id, t

    def study(self, study_id: str) -> dict[str, Any]:
        """GET /studies/{id} (retrying a few seconds while the API answers 5xx)."""
        deadline = time.monotonic() + 30
        with self.http() as http:
            while True:
                try:
                    response = http.get(f"/api/v1/studies/{study_id}")
                    if response.status_code == 200:
                        body: dict[str, Any] = response.json()
                        return body
                except httpx.TransportError:
                    pass
                assert time.monotonic() < deadline, f"GET study {study_id}: no 200 in 30 s"
                time.sleep(0.5)

    def cancel_live_studies(self) -> None:
        """Cancel every study still live (a failed case's leftovers), so that it does not
        keep the workers busy in the next case."""
        with self.connect() as conn:
            ids = [str(r[0]) for r in conn.execute(
                "SELECT id FROM studies WHERE state IN ('queued', 'running')")]
        with self.http() as http:
            for study_id in ids:
                http.post(f"/api/v1/studies/{study_id}/cancel")

    # ---- instruments ---------------------------------------------------------------------

    def connect(self) -> psycopg.Connection[Any]:
        return psycopg.connect(self.database_url, autocommit=True, connect_timeout=5)

    def worker_slot_of(self, pid: int) -> int | None:
        """The slot of the worker whose pool process is ``pid``."""
        for slot, worker in self.workers.items():
            if pid in worker.children():
                return slot
        return None

    def worker_logs(self) -> str:
        """Every worker's log, running or stopped, concatenated."""
        return "\n".join(s.log_text() for s in [*self.services.stopped, *self.services.started]
                         if s.name.startswith("worker"))

    def lines_about(self, ids: Sequence[str], chars: int = 8000) -> str:
        """The log lines of every service that name one of ``ids`` (run ids), last
        ``chars`` characters: what a failed case shows."""
        out = [f"{s.name}: {line}" for s in [*self.services.stopped, *self.services.started]
               for line in s.log_text().splitlines() if any(i in line for i in ids)]
        return "\n".join(out)[-chars:]

    def logs(self, chars: int = 4000) -> str:
        return "\n".join([s.tail(chars) for s in [*self.services.stopped,
                                                  *self.services.started]]
                         + ["--- postgres log ---", self.pg.log_tail(chars)])

    def wait(self, what: str, ready: Callable[[], T | None], timeout: float,
             poll: float = 0.02) -> T:
        return self.services.wait(what, ready, timeout, poll)


def _has_pool(worker: Service) -> Callable[[], bool | None]:
    return lambda: True if worker.children() else None


def worker_pid(worker: str) -> int | None:
    """The pid in a run's ``worker`` column (``host:pid/thread``), or None."""
    try:
        return int(worker.split("/")[0].rsplit(":", 1)[1])
    except (IndexError, ValueError):
        return None


# --------------------------------------------------------------------------------------------
# Progress sampler
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSample:
    """One run as the sampler saw it."""

    index: int
    state: str
    chunks_done: int
    chunks_total: int
    attempts: int
    lease: str | None
    worker: str


@dataclass(frozen=True)
class Sample:
    """The study and its runs (by id) at monotonic time ``t``."""

    t: float
    state: str
    runs: dict[str, RunSample]


class Progress:
    """A thread that samples a study's runs every :data:`SAMPLE_S` from PostgreSQL (direct
    SQL, not the API: it keeps sampling across an API kill, and reconnects after a database
    crash); a context manager."""

    def __init__(self, database_url: str, study_id: str) -> None:
        self.database_url, self.study_id = database_url, study_id
        self.samples: list[Sample] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="progress")

    def __enter__(self) -> Progress:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _loop(self) -> None:
        conn: psycopg.Connection[Any] | None = None
        while not self._stop.is_set():
            try:
                if conn is None:
                    conn = psycopg.connect(self.database_url, autocommit=True,
                                           connect_timeout=1)
                self._sample(conn)
            except psycopg.Error:
                if conn is not None:
                    conn.close()
                conn = None
            self._stop.wait(SAMPLE_S)
        if conn is not None:
            conn.close()

    def _sample(self, conn: psycopg.Connection[Any]) -> None:
        study = conn.execute("SELECT state FROM studies WHERE id = %s",
                             (self.study_id,)).fetchone()
        rows = conn.execute(
            "SELECT id, index, state, chunks_done, chunks_total, attempts, lease, worker "
            "FROM runs WHERE study_id = %s", (self.study_id,)).fetchall()
        t = time.monotonic()
        sample = Sample(t, study[0] if study else "?", {
            str(r[0]): RunSample(r[1], r[2], r[3], r[4], r[5], r[6], r[7]) for r in rows})
        with self._lock:
            self.samples.append(sample)

    def latest(self) -> Sample | None:
        with self._lock:
            return self.samples[-1] if self.samples else None

    def wait(self, what: str, ready: Callable[[Sample], T | None], timeout: float,
             stack: FaultStack | None = None) -> T:
        """The first non-None ``ready(sample)`` of a fresh sample; AssertionError with the
        last sample (and the stack's logs) after ``timeout``."""
        deadline = time.monotonic() + timeout
        seen: Sample | None = None
        while True:
            sample = self.latest()
            if sample is not None and sample is not seen:
                seen = sample
                value = ready(sample)
                if value is not None:
                    return value
            if time.monotonic() >= deadline:
                detail = _describe(seen)
                raise AssertionError(f"waiting for {what}: not after {timeout:g} s; {detail}"
                                     + ("\n" + stack.logs() if stack is not None else ""))
            time.sleep(SAMPLE_S / 4)

    def until_terminal(self, timeout: float) -> Sample | None:
        """Wait until the study is terminal; the sample that showed it, or None after
        ``timeout`` (the case reports a study that never ended)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            sample = self.latest()
            if sample is not None and sample.state in ("completed", "failed", "cancelled"):
                return sample
            time.sleep(SAMPLE_S / 2)
        return None

    def next_progress(self, run_id: str, after: float) -> float | None:
        """Monotonic time of the first sample after ``after`` in which run ``run_id`` had
        more chunks done (or had ended) than in the last sample at or before ``after``."""
        with self._lock:
            samples = list(self.samples)
        before = [s for s in samples if s.t <= after and run_id in s.runs]
        base = before[-1].runs[run_id].chunks_done if before else 0
        for s in samples:
            run = s.runs.get(run_id)
            if s.t > after and run is not None and (
                    run.chunks_done > base or run.state in ("succeeded", "failed",
                                                            "failed_resource", "cancelled")):
                return s.t
        return None

    def commit_times(self, run_id: str) -> list[float]:
        """Monotonic times at which the run's chunks_done was first seen to grow."""
        with self._lock:
            samples = list(self.samples)
        out, done = [], 0
        for s in samples:
            run = s.runs.get(run_id)
            if run is not None and run.chunks_done > done:
                out.extend([s.t] * (run.chunks_done - done))
                done = run.chunks_done
        return out


def _describe(sample: Sample | None) -> str:
    if sample is None:
        return "no sample yet"
    runs = ", ".join(f"#{r.index} {r.state} {r.chunks_done}/{r.chunks_total}"
                     f"{' leased' if r.lease else ''} a{r.attempts}"
                     for r in sorted(sample.runs.values(), key=lambda r: r.index))
    return f"study {sample.state}: {runs}"


def redis_messages(client: redis.Redis, queue: str = "sweeps") -> list[dict[str, Any]]:
    """The messages queued on ``queue`` (kombu's JSON envelopes), head last."""
    return [json.loads(raw) for raw in client.lrange(queue, 0, -1)]
