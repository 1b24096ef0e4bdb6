"""The worker runtime, as the service sees it: an interface, found by entry point.

The service never imports the worker package (layers: ``solver`` ← ``service`` ← ``worker``;
docs/architecture.md). Yet ``hypodyn serve`` must start the embedded pool or register the
Celery producer, and ``hypodyn worker`` must start a Celery worker. The worker package
provides an object with the :class:`WorkerRuntime` operations and advertises it under the
entry point group :data:`ENTRY_POINT_GROUP` (``pyproject.toml``); :func:`load_runtime` finds
it. An installation without the worker package (an API-only image) gets a clear error from
the commands that need one, and nothing else changes.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Protocol

from service.settings import Settings

#: The entry point group a worker runtime is advertised under.
ENTRY_POINT_GROUP = "hypodyn.runtime"


class WorkerRuntime(Protocol):
    """What the command line needs of the workers."""

    def attach(self, settings: Settings) -> None:
        """Make this process send (and, in embedded mode, run) the work it writes: embedded,
        start the in-process pool and its reaper; distributed, register the Celery producer
        as the outbox transport."""

    def detach(self) -> None:
        """Undo :meth:`attach`: stop the embedded pool (running chunks finish)."""

    def run_celery_worker(self, argv: list[str]) -> None:
        """Run a Celery worker configured from the environment (``HYPODYN_*``) with ``argv``
        (``["worker", "--queues=…", …]``) until it stops."""


class RuntimeUnavailable(RuntimeError):
    """No worker runtime is installed."""


def load_runtime() -> WorkerRuntime:
    """The installed worker runtime.

    Raises
    ------
    RuntimeUnavailable
        If no package advertises one (or more than one does).
    """
    found = list(entry_points(group=ENTRY_POINT_GROUP))
    if len(found) != 1:
        names = ", ".join(f"{ep.name} = {ep.value}" for ep in found) or "none"
        raise RuntimeUnavailable(
            f"expected one worker runtime in the entry point group {ENTRY_POINT_GROUP!r}, "
            f"found {names}; install hypodyn with its worker package "
            "(python -m pip install -e .)")
    runtime: WorkerRuntime = found[0].load()
    return runtime
