"""The pipeline-grade client against a real server (``hypodyn serve``, embedded, SQLite) over
real HTTP: a lost answer is retried with the same ``Idempotency-Key`` and creates one study; a
503 with ``Retry-After`` is waited out as the server asks, within the caller's deadline; a
server killed and started again on the same port while the client retries still gets the
call through, once; refusals raise typed errors with the server's message, and the CLI prints
them as one line.

Faults between the client and the server come from :class:`FaultyProxy`, a TCP proxy in front
of the real server (what a load balancer does while its upstream restarts): it can forward a
request and lose its answer, or answer 503 itself.
"""

from __future__ import annotations

import logging
import signal
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from typer.testing import CliRunner

from service.cli.main import app as cli
from service.client import (
    Conflict,
    HypodynClient,
    NotFound,
    RetryPolicy,
    ServerUnavailable,
    Unauthorized,
    ValidationFailed,
)
from service.db import models
from tests.e2e.procs import SERVER_START_TIMEOUT_S, free_port
from tests.kit.databases import Tenant, count
from tests.kit.factories import design_body
from tests.kit.servers import Server, embedded_server
from tests.kit.studies import MODES

pytestmark = pytest.mark.integration

#: Retries fast enough for tests (the backoff, not a Retry-After, sets the pace).
FAST = RetryPolicy(attempts=20, deadline_s=60.0, initial_backoff_s=0.05, max_backoff_s=0.5)
#: Retries that outlast a server's start on a loaded machine (imports, migrations: seconds).
PATIENT = RetryPolicy(attempts=1000, deadline_s=SERVER_START_TIMEOUT_S, initial_backoff_s=0.1,
                      max_backoff_s=1.0)


# --------------------------------------------------------------------------------------------
# A real server, and a proxy that loses answers
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One server for the module's tests (each takes its own project)."""
    with embedded_server(tmp_path_factory.mktemp("client-retries")) as s:
        yield s


@dataclass
class Seen:
    """A request as the proxy saw it."""

    method: str
    path: str
    headers: dict[str, str]


@dataclass
class FaultyProxy:
    """A proxy on a free port of 127.0.0.1 in front of ``upstream`` (one request per
    connection). ``lose`` holds ``(method, path)`` pairs whose next answer is lost (the
    request reaches the server, the client sees the connection drop); while ``unavailable``
    is positive, that many requests are answered 503 (with ``retry_after``) by the proxy."""

    upstream: int
    lose: list[tuple[str, str]] = field(default_factory=list)
    unavailable: int = 0
    retry_after: str | None = None
    seen: list[Seen] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def close(self) -> None:
        self._listener.close()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self._listener.accept()
            except OSError:
                return
            threading.Thread(target=self._handle, args=(conn,), daemon=True).start()

    def _handle(self, conn: socket.socket) -> None:
        with conn:
            head, body = _read_request(conn)
            if head is None:
                return
            lines = head.decode("latin-1").split("\r\n")
            method, path = lines[0].split(" ")[:2]
            headers = {k.strip().lower(): v.strip() for k, v in
                       (line.split(":", 1) for line in lines[1:] if ":" in line)}
            with self._lock:
                self.seen.append(Seen(method, path.split("?")[0], headers))
                if self.unavailable > 0:
                    self.unavailable -= 1
                    conn.sendall(_unavailable(self.retry_after))
                    return
                lose = (method, path.split("?")[0]) in self.lose
                if lose:
                    self.lose.remove((method, path.split("?")[0]))
            kept = [line for line in lines[1:] if line and not line.lower().startswith(
                "connection:")]
            request = "\r\n".join([lines[0], *kept, "Connection: close", "", ""]).encode(
                "latin-1") + body
            with socket.create_connection(("127.0.0.1", self.upstream), timeout=30) as up:
                up.sendall(request)
                answer = b""
                while chunk := up.recv(65536):
                    answer += chunk
            if not lose:  # a lost answer: the server did the work, the client never hears
                conn.sendall(answer)


def _read_request(conn: socket.socket) -> tuple[bytes | None, bytes]:
    """(head, body) of one HTTP request with a Content-Length body."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = conn.recv(65536)
        if not chunk:
            return None, b""
        data += chunk
    head, body = data.split(b"\r\n\r\n", 1)
    length = 0
    for line in head.split(b"\r\n")[1:]:
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            length = int(value)
    while len(body) < length:
        body += conn.recv(65536)
    return head, body


def _unavailable(retry_after: str | None) -> bytes:
    body = b'{"detail": "database unavailable, try again"}'
    extra = f"Retry-After: {retry_after}\r\n" if retry_after is not None else ""
    return (f"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(body)}\r\n{extra}Connection: close\r\n\r\n").encode() + body


@pytest.fixture()
def proxy(server: Server) -> Iterator[FaultyProxy]:
    p = FaultyProxy(server.port)
    yield p
    p.close()


def _studies(server: Server, tenant: Tenant) -> int:
    return count(server.settings, models.Study, project_id=tenant.project_id)


# --------------------------------------------------------------------------------------------
# Retries
# --------------------------------------------------------------------------------------------


def test_a_lost_answer_is_retried_with_the_same_key_and_makes_one_study(
        server: Server, proxy: FaultyProxy) -> None:
    tenant = server.tenant()
    proxy.lose += [("POST", "/api/v1/designs"), ("POST", "/api/v1/studies")]
    with HypodynClient(proxy.url, tenant.token, retry=FAST) as hd:
        design = hd.create_design(design_body())
        study = hd.submit_study(design["id"], MODES)
        assert hd.wait(study["id"], timeout=60, poll=0.1)["state"] == "completed"
    posts = [s for s in proxy.seen if s.method == "POST" and s.path == "/api/v1/studies"]
    assert len(posts) == 2  # the first answer was lost: the client sent it again
    keys = {s.headers.get("idempotency-key") for s in posts}
    assert len(keys) == 1 and uuid.UUID(keys.pop() or "").version == 4
    assert _studies(server, tenant) == 1
    assert count(server.settings, models.Design, project_id=tenant.project_id) == 1
    design_posts = [s for s in proxy.seen if s.path == "/api/v1/designs"]
    assert len(design_posts) == 2 and len({s.headers["idempotency-key"]
                                           for s in design_posts}) == 1
    # every call has its own key: a second submission is a second study
    with HypodynClient(server.url, tenant.token, retry=FAST) as hd:
        hd.submit_study(design["id"], MODES)
    assert _studies(server, tenant) == 2


def test_retry_after_is_honoured_within_the_deadline(server: Server,
                                                     proxy: FaultyProxy) -> None:
    tenant = server.tenant()
    with HypodynClient(server.url, tenant.token, retry=FAST) as hd:
        design = hd.create_design(design_body())
    proxy.unavailable, proxy.retry_after = 2, "1"
    with HypodynClient(proxy.url, tenant.token, retry=FAST) as hd:
        t0 = time.monotonic()
        assert hd.design(design["id"])["id"] == design["id"]
        waited = time.monotonic() - t0
    assert 2.0 <= waited < 10.0, waited  # twice the 1 s asked for, not FAST's 0.05 s backoff
    assert len(proxy.seen) == 3

    proxy.unavailable = 10
    with HypodynClient(proxy.url, tenant.token, retry=RetryPolicy(attempts=2)) as hd, \
            pytest.raises(ServerUnavailable) as err:
        hd.design(design["id"])
    assert err.value.status_code == 503
    assert err.value.detail == "database unavailable, try again"
    assert str(err.value) == (f"HTTP 503 (GET /api/v1/designs/{design['id']}): "
                              "database unavailable, try again")

    # a retry that would start after the deadline is not made
    with HypodynClient(proxy.url, tenant.token, retry=RetryPolicy(deadline_s=0.5)) as hd, \
            pytest.raises(ServerUnavailable):
        t0 = time.monotonic()
        hd.design(design["id"])
    assert time.monotonic() - t0 < 0.5


def test_a_server_killed_and_restarted_mid_call_gets_the_call_once(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with embedded_server(tmp_path) as server:
        tenant = server.tenant()
        with HypodynClient(server.url, tenant.token, retry=PATIENT) as hd:
            design = hd.create_design(design_body())
            serve = server.services.started[-1]
            serve.process.send_signal(signal.SIGKILL)
            serve.process.wait(timeout=10)
            server.services.stop(serve)  # reaped: no longer a service that should be up
            restarted = threading.Thread(target=lambda: (time.sleep(1.0),
                                                         server.start("serve-again")))
            restarted.start()
            try:
                with caplog.at_level(logging.WARNING, logger="service.client"):
                    study = hd.submit_study(design["id"], MODES)  # retried until it is back
            finally:
                restarted.join()
            assert any("POST /api/v1/studies: ConnectError" in r.getMessage()
                       for r in caplog.records), [r.getMessage() for r in caplog.records]
            assert hd.wait(study["id"], timeout=60, poll=0.1)["state"] == "completed"
        assert _studies(server, tenant) == 1
        assert count(server.settings, models.Design, project_id=tenant.project_id) == 1


# --------------------------------------------------------------------------------------------
# Typed errors, and the CLI's one line
# --------------------------------------------------------------------------------------------


def test_refusals_raise_typed_errors_with_the_servers_message(server: Server) -> None:
    tenant = server.tenant()
    with HypodynClient(server.url, tenant.token, retry=FAST) as hd:
        with pytest.raises(NotFound) as missing:
            hd.design("00000000-0000-0000-0000-000000000000")
        assert (missing.value.status_code, missing.value.detail) == (404, "design not found")
        assert str(missing.value) == ("HTTP 404 (GET /api/v1/designs/"
                                      "00000000-0000-0000-0000-000000000000): design not found")

        design = hd.create_design(design_body())
        hd.submit_study(design["id"], MODES, idempotency_key="nightly-1")
        with pytest.raises(Conflict) as reused:
            hd.submit_study(design["id"], {**MODES, "name": "another"},
                            idempotency_key="nightly-1")
        assert reused.value.status_code == 409 and "Idempotency-Key" in str(reused.value.detail)

        with pytest.raises(ValidationFailed) as invalid:
            hd.submit_study(design["id"], {"mesh": {"kind": "constant"},
                                           "analysis": {"kind": "modes"}, "bogus": 1})
        assert invalid.value.status_code == 422
        assert {p["loc"] for p in invalid.value.problems} == {"spec.bogus"}
    assert _studies(server, tenant) == 1

    with HypodynClient(server.url, "not-a-token", retry=FAST) as anon, \
            pytest.raises(Unauthorized) as denied:
        anon.designs()
    assert denied.value.detail == "missing or invalid bearer token"


def test_the_cli_prints_client_errors_as_one_line(server: Server) -> None:
    tenant = server.tenant()
    runner = CliRunner(env={"HYPODYN_SERVER": server.url, "HYPODYN_TOKEN": tenant.token})
    zero = "00000000-0000-0000-0000-000000000000"
    missing = runner.invoke(cli, ["status", zero])
    assert missing.exit_code == 2
    assert missing.output == f"error: HTTP 404 (GET /api/v1/studies/{zero}): study not found\n"

    closed = f"http://127.0.0.1:{free_port()}"
    down = CliRunner(env={"HYPODYN_SERVER": closed, "HYPODYN_TOKEN": tenant.token,
                          "HYPODYN_CLIENT_RETRY_DEADLINE_S": "1"}).invoke(cli, ["status", zero])
    assert down.exit_code == 1
    assert down.output.startswith(f"error: no answer (GET /api/v1/studies/{zero}): cannot "
                                  f"reach {closed}: ConnectError")
    assert down.output.count("\n") == 1 and "Traceback" not in down.output

    bad = CliRunner(env={"HYPODYN_SERVER": server.url, "HYPODYN_TOKEN": tenant.token,
                         "HYPODYN_CLIENT_RETRY_ATTEMPTS": "many"}).invoke(cli, ["status", zero])
    assert bad.exit_code == 2
    assert bad.output == "error: HYPODYN_CLIENT_RETRY_ATTEMPTS: not a number: 'many'\n"
