"""``hypodyn serve`` in a subprocess on a port of its own, over a fresh SQLite database
(embedded mode): the real server of the client and metrics tests, which can be killed and
started again on the same port. Processes are handled by :mod:`tests.e2e.procs`."""

from __future__ import annotations

import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from service.db.migrations import upgrade_database
from service.settings import Settings
from tests.e2e.procs import SERVER_START_TIMEOUT_S, Services, free_port, hypodyn_env
from tests.kit.databases import Tenant, make_tenant


@dataclass
class Server:
    """``hypodyn serve`` on ``port`` over the SQLite database of ``settings`` (which the test
    process reads and writes too)."""

    services: Services
    settings: Settings
    port: int
    env: dict[str, str]
    tmp: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, name: str = "serve") -> None:
        """Start a server process (named ``name``) on the port; wait until /health is 200."""
        self.services.start(name, ["serve", "--host", "127.0.0.1", "--port", str(self.port),
                                   "--log-level", "warning"], self.env, cwd=self.tmp)
        self.services.wait_http(self.url + "/health", SERVER_START_TIMEOUT_S)

    def tenant(self) -> Tenant:
        """A new project with a token."""
        return make_tenant(self.settings, f"tenant-{uuid.uuid4().hex[:8]}")


@contextmanager
def embedded_server(tmp: Path, **settings: str) -> Iterator[Server]:
    """A started server on a fresh SQLite database under ``tmp`` (``HYPODYN_*`` ``settings``
    added, e.g. ``HYPODYN_SWEEP_CHUNK_POINTS="1"``), stopped at the end with every process it
    started."""
    data = tmp / "data"
    local = Settings(data_dir=data, database_url=None, broker_url=None)
    upgrade_database(local)
    env: Mapping[str, str] = hypodyn_env(HYPODYN_DATA_DIR=str(data),
                                         HYPODYN_EMBEDDED_WORKERS="1", **settings)
    with Services(tmp) as services:
        server = Server(services, local, free_port(), dict(env), tmp)
        server.start()
        yield server
