"""Tokens (service.auth, service.api.authgate, hypodyn admin), on SQLite and PostgreSQL:
listing and revoking from the command line (never showing a token), expiry, read-only tokens
(403 for a write), last-used times written at most once a minute, and authentication before
the body: a real server answers 401 to a request whose body it never received."""

from __future__ import annotations

import json
import socket
from datetime import UTC, datetime, timedelta
from urllib.parse import urlsplit

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import select, update
from typer.testing import CliRunner, Result

from service.api.authgate import SCOPE_KEY
from service.api.deps import CurrentProject
from service.auth import (
    LAST_USED_RESOLUTION,
    READ_ONLY,
    READ_ONLY_REFUSED,
    create_token,
    hash_token,
    utc,
)
from service.cli.main import app as cli
from service.db.models import Project, Token
from service.db.session import write_session
from tests.kit.api import Api, serving
from tests.kit.databases import UPLOAD_LIMIT, row_counts
from tests.kit.factories import design_body

pytestmark = pytest.mark.integration

UNAUTHORIZED = {"detail": "missing or invalid bearer token"}
FORBIDDEN = {"detail": READ_ONLY_REFUSED}


def _cli(api: Api, *args: str) -> Result:
    """``hypodyn *args`` against the test database."""
    pg = api.settings.database.startswith("postgresql")
    runner = CliRunner(env={"HYPODYN_DATA_DIR": str(api.settings.data_dir),
                            "HYPODYN_DATABASE_URL": api.settings.database if pg else None})
    return runner.invoke(cli, list(args))


def _token(api: Api, project: str = "alpha", **options: object) -> tuple[str, Token]:
    with write_session(api.settings) as session:
        owner = session.scalars(select(Project).where(Project.name == project)).one()
        row, clear = create_token(session=session, project=owner, **options)  # type: ignore[arg-type]
        return clear, row


def _client(api: Api, token: str) -> TestClient:
    return TestClient(api.a.app, base_url=str(api.a.base_url),
                      headers={"Authorization": f"Bearer {token}"})


def _row(api: Api, token: str) -> Token:
    with write_session(api.settings) as session:
        row: Token = session.scalars(select(Token).where(
            Token.token_hash == hash_token(token))).one()
        session.expunge(row)
        return row


def test_tokens_are_created_listed_and_revoked_from_the_command_line(api: Api) -> None:
    created = _cli(api, "admin", "create-token", "alpha", "--label", "pipeline", "--read-only",
                   "--expires-in", "30")
    assert created.exit_code == 0, created.output
    token = created.stdout.strip()
    assert len(token) == 43 and "read-only" in created.stderr
    row = _row(api, token)
    assert row.scope == READ_ONLY and row.label == "pipeline"
    expires = utc(row.expires_at)
    assert expires is not None
    assert abs(expires - (datetime.now(UTC) + timedelta(days=30))) < timedelta(minutes=1)

    listed = _cli(api, "admin", "list-tokens", "alpha", "--json")
    assert listed.exit_code == 0, listed.output
    rows = {r["id"]: r for r in json.loads(listed.stdout)}
    assert len(rows) == 2 and {r["project"] for r in rows.values()} == {"alpha"}
    mine = rows[str(row.id)]
    assert mine == {"id": str(row.id), "project": "alpha", "label": "pipeline",
                    "scope": "read-only", "created": mine["created"],
                    "expires_at": expires.isoformat(timespec="seconds"), "last_used_at": None,
                    "revoked": False, "state": "active"}
    table = _cli(api, "admin", "list-tokens").stdout
    header, *lines = table.splitlines()
    assert header.split() == ["ID", "PROJECT", "LABEL", "SCOPE", "CREATED", "EXPIRES", "LAST",
                              "USED", "STATE"]
    assert len(lines) == 3 and {line.split()[1] for line in lines} == {"alpha", "beta"}
    for secret in (token, api.tenant_a.token, hash_token(token), hash_token(api.tenant_a.token)):
        assert secret not in table and secret not in listed.stdout

    with _client(api, token) as client:
        assert client.get("/designs").status_code == 200
        revoked = _cli(api, "admin", "revoke-token", str(row.id))
        assert revoked.exit_code == 0 and "revoked" in revoked.stderr
        r = client.get("/designs")  # the very next request
        assert r.status_code == 401 and r.json() == UNAUTHORIZED
    again = json.loads(_cli(api, "admin", "list-tokens", "alpha", "--json").stdout)
    assert [(r["revoked"], r["state"]) for r in again if r["id"] == str(row.id)] == [
        (True, "revoked")]
    assert "already revoked" in _cli(api, "admin", "revoke-token", str(row.id)).stderr
    unknown = _cli(api, "admin", "revoke-token", "00000000-0000-0000-0000-000000000000")
    assert unknown.exit_code == 2 and "no token 00000000" in unknown.stderr
    bad = _cli(api, "admin", "revoke-token", "pipeline")
    assert bad.exit_code == 2 and "not a token id" in bad.stderr
    assert _cli(api, "admin", "list-tokens", "gamma").exit_code == 2


def test_expiry_is_checked_on_every_request(api: Api) -> None:
    token, row = _token(api, expires_at=datetime.now(UTC) + timedelta(hours=1))
    with _client(api, token) as client:
        assert client.get("/designs").status_code == 200
        with write_session(api.settings) as session:
            session.execute(update(Token).where(Token.id == row.id).values(
                expires_at=datetime.now(UTC) - timedelta(seconds=1)))
        r = client.get("/designs")
        assert r.status_code == 401 and r.json() == UNAUTHORIZED
    state = json.loads(_cli(api, "admin", "list-tokens", "alpha", "--json").stdout)
    assert [r["state"] for r in state if r["id"] == str(row.id)] == ["expired"]
    for value, why in (("2020-01-01", "is in the past"), ("-3", "positive number"),
                       ("soon", "neither a number of days nor an ISO date")):
        refused = _cli(api, "admin", "create-token", "alpha", "--expires-in", value)
        assert refused.exit_code == 2 and why in refused.stderr, refused.output
    dated = _cli(api, "admin", "create-token", "alpha", "--expires-in", "2099-01-31")
    assert dated.exit_code == 0, dated.output
    expires = utc(_row(api, dated.stdout.strip()).expires_at)
    assert expires == datetime(2099, 1, 31, tzinfo=UTC)


def test_read_only_tokens_may_read_and_not_write(api: Api) -> None:
    design = api.a.post("/designs", json=design_body()).json()
    token, _ = _token(api, scope=READ_ONLY)
    before = row_counts(api.settings)
    with _client(api, token) as client:
        assert client.get("/designs").json()["count"] == 1
        assert client.get(f"/designs/{design['id']}").status_code == 200
        for method, path in (("POST", "/designs"), ("POST", "/studies"),
                             ("DELETE", f"/designs/{design['id']}"),
                             ("PUT", f"/designs/{design['id']}")):
            r = client.request(method, path, json=design_body(backlash=2e-4))
            assert r.status_code == 403, (method, path, r.text)
            assert r.json() == FORBIDDEN
    assert row_counts(api.settings) == before


def test_last_use_is_recorded_at_most_once_a_minute(api: Api) -> None:
    token, row = _token(api)
    assert row.last_used_at is None
    with _client(api, token) as client:
        client.get("/designs")
        first = utc(_row(api, token).last_used_at)
        assert first is not None and datetime.now(UTC) - first < timedelta(seconds=30)
        client.get("/designs")
        assert utc(_row(api, token).last_used_at) == first  # no write within the minute
        earlier = datetime.now(UTC) - LAST_USED_RESOLUTION - timedelta(seconds=1)
        with write_session(api.settings) as session:
            session.execute(update(Token).where(Token.id == row.id).values(
                last_used_at=earlier))
        client.get("/designs")
        later = utc(_row(api, token).last_used_at)
        assert later is not None and later > first
    listed = json.loads(_cli(api, "admin", "list-tokens", "alpha", "--json").stdout)
    assert [r["last_used_at"] for r in listed if r["id"] == str(row.id)] == [
        later.isoformat(timespec="seconds")]


def _partial_post(url: str, headers: dict[str, str], declared: int, sent: int,
                  wait_s: float = 10.0) -> bytes:
    """POST ``/api/v1/designs`` announcing ``declared`` body bytes and sending only ``sent``;
    whatever the server answers before closing or within ``wait_s``."""
    parts = urlsplit(url)
    assert parts.hostname is not None and parts.port is not None
    head = "".join(f"{k}: {v}\r\n" for k, v in {
        "Host": parts.netloc, "Content-Type": "application/json",
        "Content-Length": str(declared), **headers}.items())
    received = b""
    with socket.create_connection((parts.hostname, parts.port), timeout=wait_s) as s:
        s.sendall(f"POST /api/v1/designs HTTP/1.1\r\n{head}\r\n".encode() + b"[" * sent)
        try:
            while chunk := s.recv(65536):
                received += chunk
        except TimeoutError:
            pass
    return received


def test_the_token_is_checked_before_the_body_is_read(api: Api) -> None:
    """Over real HTTP: 1 kB of a 900 kB body (under the upload limit) is sent and the rest
    never is; a request without a valid token is answered at once and its connection closed,
    while an authenticated one waits for its body, as it must."""
    declared = UPLOAD_LIMIT - 100_000
    read_only, _ = _token(api, scope=READ_ONLY)
    with serving(api.a.app) as url:
        for headers, status, detail in (
                ({}, 401, UNAUTHORIZED),
                ({"Authorization": "Bearer not-a-token"}, 401, UNAUTHORIZED),
                ({"Authorization": f"Bearer {read_only}"}, 403, FORBIDDEN)):
            reply = _partial_post(url, headers, declared, 1000)
            head, _, body = reply.partition(b"\r\n\r\n")
            assert head.startswith(f"HTTP/1.1 {status} ".encode()), reply[:200]
            assert b"connection: close" in head.lower()
            assert json.loads(body) == detail
        waiting = _partial_post(url, {"Authorization": f"Bearer {api.tenant_a.token}"},
                                declared, 1000, wait_s=1.0)
        assert waiting == b""  # the route reads the body: no answer before it is complete
    assert row_counts(api.settings)["designs"] == 0


def test_routes_without_the_gate_still_authenticate(api: Api) -> None:
    """current_project checks the token itself when no gate put an identity in the scope."""
    bare = FastAPI()

    @bare.post("/whoami")
    def whoami(project: CurrentProject) -> dict[str, str]:
        return {"project": project.name}

    read_only, _ = _token(api, scope=READ_ONLY)
    bare.state.settings = api.settings
    with TestClient(bare) as client:
        assert client.post("/whoami").status_code == 401
        ok = client.post("/whoami", headers={"Authorization": f"Bearer {api.tenant_b.token}"})
        assert ok.status_code == 200 and ok.json() == {"project": "beta"}
        refused = client.post("/whoami", headers={"Authorization": f"Bearer {read_only}"})
        assert refused.status_code == 403 and refused.json() == FORBIDDEN
    assert SCOPE_KEY == "hypodyn.auth"
