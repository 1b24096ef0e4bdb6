"""``GET /metrics``: the request histogram by route template, method and status, and the queue
gauges read from the database at scrape time, checked against the rows themselves: exactly, on
SQLite and PostgreSQL, for jobs put in every state by hand; and over real HTTP while a real
server (``hypodyn serve``, embedded) computes a study."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families
from pydantic import SecretStr
from sqlalchemy import func, select, update

from service.api.app import create_app
from service.client import HypodynClient
from service.db import models
from service.db.migrations import upgrade_database
from service.db.models import utcnow
from service.db.session import session_factory, write_session
from service.settings import Settings
from tests.kit import ROOT
from tests.kit.databases import make_tenant
from tests.kit.factories import design_body
from tests.kit.servers import embedded_server
from tests.kit.studies import Submit, nltv_spec

pytestmark = pytest.mark.integration

#: A sample: (metric name, sorted label pairs).
Key = tuple[str, tuple[tuple[str, str], ...]]


def _samples(text: str) -> dict[Key, float]:
    return {(s.name, tuple(sorted(s.labels.items()))): s.value
            for family in text_string_to_metric_families(text) for s in family.samples}


def _get(samples: dict[Key, float], name: str, **labels: str) -> float | None:
    return samples.get((name, tuple(sorted(labels.items()))))


def _by_state(samples: dict[Key, float], name: str) -> dict[str, float]:
    return {dict(labels)["state"]: v for (n, labels), v in samples.items() if n == name}


def _run_states(settings: Settings) -> dict[str, int]:
    with session_factory(settings)() as session:
        return {state: int(n) for state, n in session.execute(
            select(models.Run.state, func.count()).group_by(models.Run.state))}


@pytest.fixture()
def client(db: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(db)) as c:
        yield c


def test_queue_gauges_match_the_database(db: Settings, submit: Submit,
                                         client: TestClient) -> None:
    study_id = submit(db, nltv_spec(n_runs=5), dispatch=False)
    now = utcnow()
    with write_session(db) as session:
        runs = session.scalars(select(models.Run).where(models.Run.study_id == study_id)
                               .order_by(models.Run.index)).all()
        # leased and beating; leased and silent for an hour; between chunks; done; queued
        for run, (state, lease, beat) in zip(runs, [
                ("running", "L0", now - timedelta(seconds=2)),
                ("running", "L1", now - timedelta(hours=1)),
                ("running", None, now - timedelta(minutes=5)),
                ("succeeded", None, None), ("queued", None, None)], strict=True):
            run.state, run.lease, run.heartbeat_at = state, lease, beat
        study = session.get_one(models.Study, study_id)
        session.add(models.DurabilityAnalysis(
            project_id=study.project_id, study_id=study_id, scope="study", spec={},
            state="running", lease="A0", heartbeat_at=now - timedelta(seconds=10)))
        rows = session.scalars(select(models.OutboxMessage).order_by(
            models.OutboxMessage.task_id)).all()
        assert len(rows) == 5
        rows[0].dispatched_at = rows[1].dispatched_at = now
        rows[1].acked_at = now  # acknowledged: no longer counted

    scraped = client.get("/metrics")
    assert scraped.status_code == 200
    assert scraped.headers["content-type"].startswith("text/plain; version=")
    samples = _samples(scraped.text)
    assert _get(samples, "hypodyn_database_up") == 1.0
    assert _by_state(samples, "hypodyn_runs") == {
        "queued": 1, "running": 3, "succeeded": 1, "failed": 0, "failed_resource": 0,
        "cancelled": 0}
    assert _by_state(samples, "hypodyn_runs") == {**dict.fromkeys(_by_state(
        samples, "hypodyn_runs"), 0), **_run_states(db)}
    assert _by_state(samples, "hypodyn_analyses") == {
        "queued": 0, "running": 1, "succeeded": 0, "failed": 0, "failed_resource": 0}
    assert _by_state(samples, "hypodyn_studies")["queued"] == 1
    assert _get(samples, "hypodyn_queue_jobs_waiting", queue="sweeps") == 2  # between, queued
    assert _get(samples, "hypodyn_queue_jobs_leased", queue="sweeps") == 2
    assert _get(samples, "hypodyn_queue_jobs_waiting", queue="mesh") == 0
    assert _get(samples, "hypodyn_queue_jobs_leased", queue="mesh") == 1
    assert _get(samples, "hypodyn_jobs_heartbeat_fresh", kind="run") == 1
    assert _get(samples, "hypodyn_jobs_heartbeat_stale", kind="run") == 1
    assert _get(samples, "hypodyn_jobs_heartbeat_fresh", kind="analysis") == 1
    run_age = _get(samples, "hypodyn_heartbeat_newest_age_seconds", kind="run")
    analysis_age = _get(samples, "hypodyn_heartbeat_newest_age_seconds", kind="analysis")
    assert run_age is not None and 2 <= run_age < 30
    assert analysis_age is not None and 10 <= analysis_age < 40
    assert _get(samples, "hypodyn_outbox_messages", queue="sweeps", status="pending") == 3
    assert _get(samples, "hypodyn_outbox_messages", queue="sweeps", status="dispatched") == 1
    assert _get(samples, "hypodyn_outbox_messages", queue="mesh", status="pending") == 0
    assert _get(samples, "hypodyn_broker_up") is None  # no broker configured

    with write_session(db) as session:  # the next scrape reads the database again
        session.execute(update(models.Run).where(models.Run.study_id == study_id)
                        .values(state="succeeded", lease=None))
    again = _samples(client.get("/metrics").text)
    assert _by_state(again, "hypodyn_runs")["succeeded"] == 5
    assert _get(again, "hypodyn_queue_jobs_leased", queue="sweeps") == 0
    assert _get(again, "hypodyn_heartbeat_newest_age_seconds", kind="run") is None


def test_request_latency_by_route_template_method_and_status(db: Settings,
                                                            client: TestClient) -> None:
    tenant = make_tenant(db, "metrics")
    unknown = uuid.uuid4()
    auth = {"Authorization": f"Bearer {tenant.token}"}
    assert client.get(f"/api/v1/studies/{unknown}", headers=auth).status_code == 404
    assert client.get(f"/api/v1/studies/{unknown}", headers=auth).status_code == 404
    assert client.get(f"/api/v1/studies/{unknown}").status_code == 401  # the gate answers
    assert client.get("/no/such/path").status_code == 404
    samples = _samples(client.get("/metrics").text)
    name = "hypodyn_http_request_duration_seconds_count"
    route = "/api/v1/studies/{study_id}"
    assert _get(samples, name, method="GET", route=route, status="404") == 2
    assert _get(samples, name, method="GET", route="unmatched", status="401") == 1  # unrouted
    assert _get(samples, name, method="GET", route="unmatched", status="404") == 1
    routes = {dict(labels)["route"] for (n, labels), _ in samples.items() if n == name}
    assert not any(str(unknown) in r for r in routes)  # templates, never raw paths
    assert _get(samples, "hypodyn_http_request_duration_seconds_bucket", method="GET",
                route=route, status="404", le="+Inf") == 2


def test_a_metrics_token_guards_the_endpoint(db: Settings) -> None:
    guarded = db.model_copy(update={"metrics_token": SecretStr("scrape-me")})
    with TestClient(create_app(guarded)) as c:
        denied = c.get("/metrics")
        assert denied.status_code == 401
        assert denied.json() == {"detail": "missing or invalid metrics token"}
        assert c.get("/metrics", headers={"Authorization": "Bearer wrong"}).status_code == 401
        ok = c.get("/metrics", headers={"Authorization": "Bearer scrape-me"})
        assert ok.status_code == 200 and "hypodyn_runs" in ok.text
    assert "/metrics" not in create_app(db).openapi()["paths"]


def test_scraping_a_real_server_during_a_study(tmp_path: Path) -> None:
    with embedded_server(tmp_path, HYPODYN_SWEEP_CHUNK_POINTS="1") as server:
        tenant = server.tenant()
        with HypodynClient(server.url, tenant.token) as hd:
            design = hd.create_design(design_body())
            study = hd.submit_study(design["id"], nltv_spec(n_runs=3, n=3, record_cycles=4))
            matched = matched_running = 0
            deadline = time.monotonic() + 180
            while hd.study(study["id"])["state"] not in ("completed", "failed", "cancelled"):
                assert time.monotonic() < deadline, "study not done"
                before = _run_states(server.settings)
                scraped = httpx.get(server.url + "/metrics", timeout=10)
                after = _run_states(server.settings)
                assert scraped.status_code == 200
                if before == after:  # nothing moved while the scrape ran: it must agree
                    runs = _by_state(_samples(scraped.text), "hypodyn_runs")
                    assert runs == {**dict.fromkeys(runs, 0), **before}, (runs, before)
                    matched += 1
                    matched_running += before.get("running", 0) > 0
                time.sleep(0.1)
            assert hd.wait(study["id"], timeout=10)["state"] == "completed"
        final = _samples(httpx.get(server.url + "/metrics", timeout=10).text)
    assert matched_running >= 1, matched  # at least one scrape agreed while runs were running
    assert _by_state(final, "hypodyn_runs")["succeeded"] == 3
    assert _by_state(final, "hypodyn_studies")["completed"] == 1
    assert _get(final, "hypodyn_queue_jobs_waiting", queue="sweeps") == 0
    assert _get(final, "hypodyn_outbox_messages", queue="sweeps", status="pending") == 0
    polls = _get(final, "hypodyn_http_request_duration_seconds_count", method="GET",
                 route="/api/v1/studies/{study_id}", status="200")
    assert polls is not None and polls >= matched
    assert _get(final, "hypodyn_http_request_duration_seconds_count", method="POST",
                route="/api/v1/studies", status="201") == 1


#: One server process: ``argv[2]`` requests to /health, then its /metrics on stdout.
ONE_PROCESS = """
import sys
from pathlib import Path

from fastapi.testclient import TestClient

from service.api.app import create_app
from service.settings import Settings

with TestClient(create_app(Settings(data_dir=Path(sys.argv[1])))) as client:
    for _ in range(int(sys.argv[2])):
        assert client.get("/health").status_code == 200
    sys.stdout.write(client.get("/metrics").text)
"""


def test_several_server_processes_report_their_sum(tmp_path: Path) -> None:
    data = tmp_path / "data"
    upgrade_database(Settings(data_dir=data, database_url=None, broker_url=None))
    shared = tmp_path / "prometheus"
    shared.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("HYPODYN_")}
    env.update(PROMETHEUS_MULTIPROC_DIR=str(shared), PYTHONPATH=str(ROOT))
    first, second = (_samples(subprocess.run(
        [sys.executable, "-c", ONE_PROCESS, str(data), str(n)], env=env, cwd=tmp_path,
        capture_output=True, text=True, timeout=120, check=True).stdout) for n in (2, 3))
    name = "hypodyn_http_request_duration_seconds_count"
    assert _get(first, name, method="GET", route="/health", status="200") == 2
    assert _get(second, name, method="GET", route="/health", status="200") == 5  # both
    assert _get(second, name, method="GET", route="/metrics", status="200") == 1  # the first's
    assert _by_state(second, "hypodyn_runs")["queued"] == 0  # the database gauges too
    assert _get(second, "process_resident_memory_bytes") is None  # per process: left out
