"""The worker runtime the service's command line loads by entry point (``service.runtime``).

``pyproject.toml`` advertises :data:`RUNTIME` in the group ``hypodyn.runtime``.
"""

from __future__ import annotations

from service.outbox import clear_transport, current_transport, set_transport
from service.settings import Settings


class Runtime:
    """Embedded pool or Celery producer, and the Celery worker (see
    :class:`service.runtime.WorkerRuntime`)."""

    def attach(self, settings: Settings) -> None:
        if settings.mode == "embedded":
            from worker.embedded import start_embedded_pool

            start_embedded_pool(settings)
        else:
            from worker.celery_app import CeleryTransport

            set_transport(CeleryTransport(settings))

    def detach(self) -> None:
        from worker.embedded import stop_embedded_pool

        stop_embedded_pool()
        transport = current_transport()
        if transport is not None:
            clear_transport(transport)

    def run_celery_worker(self, argv: list[str]) -> None:
        from worker.celery_app import app

        app.worker_main(argv)


#: The runtime object of the entry point.
RUNTIME = Runtime()
