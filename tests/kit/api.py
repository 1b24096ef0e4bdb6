"""The clients of the API tests: one in-process app, authenticated as projects A and B; and
:func:`serving`, an app behind a real uvicorn server in a thread."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

from service.settings import Settings
from tests.kit.databases import Tenant

if TYPE_CHECKING:
    from fastapi import FastAPI
    from fastapi.testclient import TestClient


@dataclass
class Api:
    """Clients of one app: ``a`` and ``b`` authenticated as projects A and B."""

    settings: Settings
    a: TestClient
    b: TestClient
    anon: TestClient
    tenant_a: Tenant
    tenant_b: Tenant


def free_port() -> int:
    """A TCP port of 127.0.0.1 that nothing listens on (now)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@contextmanager
def serving(app: FastAPI) -> Iterator[str]:
    """``app`` served by uvicorn over real HTTP in a thread of this process; its base URL
    (``http://127.0.0.1:<port>``). The server stops when the block ends."""
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_level="warning", lifespan="off"))
    thread = threading.Thread(target=server.run, name=f"uvicorn:{port}", daemon=True)
    thread.start()
    deadline = time.monotonic() + 30.0
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=30.0)
