"""Subprocesses of the end-to-end tests: free ports, the ``hypodyn`` command, long-running
services (``hypodyn serve``, ``hypodyn worker``) each in its own process group with a log file,
bounded waits that fail with the logs, and a teardown that leaves no process behind.

Every service is started with ``start_new_session=True``, so a signal to its process group
reaches the service and everything it forked (a Celery worker's prefork pool). Stopping is
SIGTERM to the group, then SIGKILL after a timeout, then a check that no live process of the
group is left.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TypeVar

import httpx
import pytest

#: The repository root (the working directory of every subprocess unless told otherwise).
ROOT = Path(__file__).resolve().parents[2]
#: PostgreSQL database of the distributed stack (dropped and created at its start).
PG_DATABASE = "hypodyn_e2e"
#: Redis database of the distributed stack (flushed at its start and end).
REDIS_URL = os.environ.get("HYPODYN_TEST_REDIS", "redis://127.0.0.1:6379/5")
#: Bounded wait for ``hypodyn serve`` to answer /health, s (migrations, imports and, the
#: first time only, numba's cache).
SERVER_START_TIMEOUT_S = 60.0
#: Seconds a service gets to exit after SIGTERM before its group is killed.
STOP_TIMEOUT_S = 20.0
#: Characters of a log shown in a failure message.
LOG_TAIL_CHARS = 6000
#: Log lines that mean something went wrong: a traceback, or an ERROR/CRITICAL record of
#: uvicorn (``ERROR:    ...``) or Celery (``[time: ERROR/MainProcess] ...``).
TROUBLE = re.compile(r"^(ERROR|CRITICAL):|: (ERROR|CRITICAL)/|^Traceback \(most recent call",
                     re.MULTILINE)

T = TypeVar("T")


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def hypodyn_executable() -> str:
    """The ``hypodyn`` console script of this interpreter's installation."""
    beside = Path(sys.executable).parent / "hypodyn"
    if beside.is_file():
        return str(beside)
    found = shutil.which("hypodyn")
    if found is None:
        pytest.fail("the hypodyn command is not installed: pip install -e '.[test]'")
    return found


def hypodyn_env(**settings: str) -> dict[str, str]:
    """This process's environment without any ``HYPODYN_*`` variable, plus ``settings``
    (e.g. ``HYPODYN_DATA_DIR=...``) and unbuffered Python output (logs arrive as written)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("HYPODYN_")}
    env["PYTHONUNBUFFERED"] = "1"
    env.update(settings)
    return env


def hypodyn(args: Sequence[str], env: Mapping[str, str], *, cwd: Path = ROOT,
            timeout: float = 120.0, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run ``hypodyn ARGS`` to completion (bounded by ``timeout``); with ``check``, fail the
    test with its output unless it exits 0."""
    argv = [hypodyn_executable(), *args]
    try:
        done = subprocess.run(argv, env=dict(env), cwd=cwd, capture_output=True, text=True,
                              timeout=timeout, check=False)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"`hypodyn {' '.join(args)}` still running after {timeout:g} s\n"
                    f"stdout:\n{exc.stdout!r}\nstderr:\n{exc.stderr!r}")
    if check and done.returncode != 0:
        pytest.fail(f"`hypodyn {' '.join(args)}` exited {done.returncode}\n"
                    f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}")
    return done


def _group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``, from /proc."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # pid (comm) state ppid pgrp ...: comm may contain spaces, so split after ")"
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(entry.name))
    return members


@dataclass
class Service:
    """A long-running subprocess, the leader of its own process group, logging to a file."""

    name: str
    argv: list[str]
    process: subprocess.Popen[bytes]
    log: Path

    @property
    def pid(self) -> int:
        return self.process.pid

    def alive(self) -> bool:
        return self.process.poll() is None

    def children(self) -> set[int]:
        """Pids of the service's direct children (a Celery worker's pool processes)."""
        path = Path(f"/proc/{self.pid}/task/{self.pid}/children")
        try:
            return {int(p) for p in path.read_text().split()}
        except OSError:
            return set()

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def tail(self, chars: int = LOG_TAIL_CHARS) -> str:
        return f"--- {self.name} log ({self.log}), last {chars} chars ---\n" + (
            self.log_text()[-chars:])

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> None:
        """SIGTERM to the group, SIGKILL to it if anything of it is still alive after
        ``timeout``; AssertionError if a process of the group survives that too."""
        for sig, grace in ((signal.SIGTERM, timeout), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                pass
            if self._gone(grace):
                return
        raise AssertionError(f"{self.name}: processes {_group_members(self.pid)} of its "
                             "group survived SIGKILL")

    def _gone(self, timeout: float) -> bool:
        """Wait until the leader is reaped and no live process of the group is left."""
        deadline = time.monotonic() + timeout
        while True:
            if self.process.poll() is not None and not _group_members(self.pid):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)


@dataclass
class Services:
    """The services of one test setup; a context manager that stops them all (newest first)
    on exit, whatever happened."""

    log_dir: Path
    started: list[Service] = field(default_factory=list)
    stopped: list[Service] = field(default_factory=list)

    def __enter__(self) -> Services:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is not None:  # a failure inside the block: show what the services said
            print(self.logs())
        self.stop_all()

    def start(self, name: str, args: Sequence[str], env: Mapping[str, str], *,
              cwd: Path = ROOT) -> Service:
        """Start ``hypodyn ARGS`` as service ``name`` (stdout and stderr to ``<name>.log``)."""
        return self.start_command(name, [hypodyn_executable(), *args], env, cwd=cwd)

    def start_command(self, name: str, argv: Sequence[str], env: Mapping[str, str], *,
                      cwd: Path = ROOT) -> Service:
        """Start any program ``ARGV`` (e.g. ``redis-server``) as service ``name``, in its own
        process group, stdout and stderr to ``<name>.log`` (a name must be new: a restarted
        service gets a new one, e.g. ``redis-2``)."""
        argv = list(argv)
        log = self.log_dir / f"{name}.log"
        if any(s.name == name for s in [*self.started, *self.stopped]):
            raise ValueError(f"service name {name!r} already used in {self.log_dir}")
        with log.open("wb") as out:
            process = subprocess.Popen(argv, env=dict(env), cwd=cwd, stdout=out,
                                       stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                       start_new_session=True)
        service = Service(name, argv, process, log)
        self.started.append(service)
        return service

    def stop(self, service: Service) -> None:
        """Stop one service now (SIGTERM, then SIGKILL); its log stays in :meth:`logs`."""
        self.started.remove(service)
        self.stopped.append(service)
        service.stop()

    def kill(self, service: Service, sig: signal.Signals = signal.SIGKILL,
             timeout: float = STOP_TIMEOUT_S, *, group: bool = True) -> float:
        """Send ``sig`` to the whole process group of ``service`` (a fault: SIGKILL of a
        container), or with ``group=False`` to its leader only (SIGTERM as an orchestrator
        sends it: a Celery worker's warm shutdown), and wait until no process of the group is
        left, SIGKILL after ``timeout``; the monotonic time the signal was sent."""
        self.started.remove(service)
        self.stopped.append(service)
        sent = time.monotonic()
        try:
            if group:
                os.killpg(service.pid, sig)
            else:
                os.kill(service.pid, sig)
        except ProcessLookupError:
            pass
        if not service._gone(timeout):
            service.stop(timeout=0.0)
        return sent

    def stop_all(self) -> None:
        errors = []
        while self.started:
            service = self.started[-1]
            try:
                self.stop(service)
            except (AssertionError, subprocess.TimeoutExpired) as exc:
                errors.append(f"{service.name}: {exc}")
        assert not errors, "; ".join(errors)

    def assert_clean_logs(self) -> None:
        """No service, running or stopped, logged a traceback or an ERROR/CRITICAL record."""
        for service in [*self.stopped, *self.started]:
            text = service.log_text()
            found = TROUBLE.search(text)
            assert found is None, (f"{service.name} logged trouble at offset {found.start()}:"
                                   f"\n{text[max(0, found.start() - 500):found.start() + 3000]}")

    def logs(self) -> str:
        """The tail of every service's log (stopped ones first), for a failure report."""
        return "\n".join(s.tail() for s in [*self.stopped, *self.started])

    def wait(self, what: str, ready: Callable[[], T | None], timeout: float,
             poll: float = 0.2) -> T:
        """Poll ``ready()`` until it returns something other than None, failing the test with
        every log if a service dies or ``timeout`` passes first."""
        deadline = time.monotonic() + timeout
        while True:
            value = ready()
            if value is not None:
                return value
            dead = [s for s in self.started if not s.alive()]
            if dead:
                pytest.fail(f"waiting for {what}: {', '.join(s.name for s in dead)} exited "
                            f"({', '.join(str(s.process.returncode) for s in dead)})\n"
                            + self.logs())
            if time.monotonic() >= deadline:
                pytest.fail(f"waiting for {what}: not done after {timeout:g} s\n" + self.logs())
            time.sleep(poll)

    def wait_http(self, url: str, timeout: float) -> httpx.Response:
        """Wait until GET ``url`` answers 200."""

        def ok() -> httpx.Response | None:
            try:
                response = httpx.get(url, timeout=2.0)
            except httpx.TransportError:
                return None
            return response if response.status_code == 200 else None

        return self.wait(f"GET {url} to answer 200", ok, timeout)

    def wait_log(self, service: Service, text: str, timeout: float) -> None:
        """Wait until ``text`` appears in ``service``'s log."""
        self.wait(f"{text!r} in the {service.name} log",
                  lambda: True if text in service.log_text() else None, timeout)


def create_tenant(env: Mapping[str, str], project: str) -> str:
    """``hypodyn admin create-project`` then ``create-token`` as subprocesses on the database
    of ``env``: the new project's token."""
    created = json.loads(hypodyn(["admin", "create-project", project, "--json"], env).stdout)
    assert created["name"] == project and created["id"], created
    issued = hypodyn(["admin", "create-token", project, "--label", "e2e"], env)
    token = issued.stdout.strip()
    assert token and "\n" not in token and len(token) >= 32, issued.stdout
    assert "cannot be shown again" in issued.stderr, issued.stderr
    return token


def serve(services: Services, name: str, env: Mapping[str, str], cwd: Path) -> str:
    """Start ``hypodyn serve`` as service ``name`` on a free port of 127.0.0.1 and wait until
    its /health answers 200; its URL."""
    port = free_port()
    services.start(name, ["serve", "--host", "127.0.0.1", "--port", str(port),
                          "--log-level", "info"], env, cwd=cwd)
    url = f"http://127.0.0.1:{port}"
    services.wait_http(f"{url}/health", SERVER_START_TIMEOUT_S)
    return url


@dataclass(frozen=True)
class Stack:
    """A running hypodyn: its URL, a project token, the mode and database dialect its
    /health must report, the environment its processes got (for more ``hypodyn`` commands),
    its services and a scratch folder."""

    url: str
    token: str
    mode: str
    dialect: str
    env: dict[str, str]
    services: Services
    tmp: Path
