"""Property-based fuzzing of the OpenAPI document with Schemathesis (docs/reliability.md §5), in
process over ASGI, authenticated as a project that owns a design, an LTCA dataset and stored
results: no request may crash the server (5xx), and every response must be declared in the
document and match its schema. It runs once per database of the ``api`` fixture, SQLite and
PostgreSQL (which refuses what SQLite stores, such as NUL in text: docs/input-validation.md);
about 10 s each at the default 6 examples per operation (HYPODYN_FUZZ_EXAMPLES=40 on PostgreSQL:
about 4 minutes, 0 failures)."""

from __future__ import annotations

import os
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from tests.kit.api import Api
from tests.kit.factories import design_body, insert_results, ltca_csv

pytestmark = pytest.mark.integration

#: Examples per operation: few, to keep the suite fast; HYPODYN_FUZZ_EXAMPLES=200 digs deeper.
MAX_EXAMPLES = int(os.environ.get("HYPODYN_FUZZ_EXAMPLES", "6"))


def _fuzz(operation: Any, headers: dict[str, str], checks: list[Any]) -> None:
    @settings(max_examples=MAX_EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(case=operation.as_strategy())
    def run(case: Any) -> None:
        case.validate_response(case.call(headers=headers), checks=checks)

    run()


def test_no_operation_crashes_or_leaves_its_schema(api: Api) -> None:
    design = api.a.post("/designs", json=design_body()).json()
    api.a.post(f"/designs/{design['id']}/ltca", content=ltca_csv(),
               headers={"Content-Type": "text/csv"})
    insert_results(api.settings, api.tenant_a.project_id, design["id"], [[1e-6, 3e-6]])
    schema = schemathesis.openapi.from_asgi("/openapi.json", api.a.app)
    c = schemathesis.checks
    checks = [c.not_a_server_error, c.status_code_conformance, c.content_type_conformance,
              c.response_schema_conformance, c.ignored_auth]
    headers = {"Authorization": f"Bearer {api.tenant_a.token}"}
    failures: list[str] = []
    for result in schema.get_all_operations():
        operation = result.ok()
        try:
            _fuzz(operation, headers, checks)
        except (Exception, BaseExceptionGroup) as exc:  # collect all failures, report together
            failures.append(f"{operation.label}: {type(exc).__name__}: {str(exc)[:800]}")
    assert not failures, "\n\n".join(failures)
