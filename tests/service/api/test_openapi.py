"""The OpenAPI document: tags, summaries, stable operation ids, documented auth and errors."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi import FastAPI

pytestmark = pytest.mark.integration


def _operations(app: FastAPI) -> list[tuple[str, str, dict[str, Any]]]:
    return [(path, method, op) for path, item in app.openapi()["paths"].items()
            for method, op in item.items()]


def test_every_operation_is_tagged_summarised_and_named_after_its_tag(app: FastAPI) -> None:
    ops = _operations(app)
    assert len(ops) >= 20
    ids = [op["operationId"] for _, _, op in ops]
    assert len(set(ids)) == len(ids)
    for path, method, op in ops:
        assert op.get("summary"), (method, path)
        assert op["operationId"] == f"{op['tags'][0]}-{op['operationId'].split('-', 1)[1]}"
    assert "designs-create_design" in ids and "ltca-upload_ltca" in ids


def test_data_endpoints_declare_bearer_auth_and_error_shapes(app: FastAPI) -> None:
    spec = app.openapi()
    assert spec["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
    for path, method, op in _operations(app):
        if not path.startswith("/api/v1/"):
            assert "security" not in op, path
            continue
        assert op["security"] == [{"HTTPBearer": []}], (method, path)
        for code in ("401", "404", "422"):
            assert code in op["responses"], (method, path, code)
    problem = spec["components"]["schemas"]["ValidationProblem"]
    assert problem["properties"]["detail"]["items"]["$ref"].endswith("/Problem")
    assert "HTTPValidationError" not in spec["components"]["schemas"]


def test_units_are_in_field_descriptions(app: FastAPI) -> None:
    schemas = app.openapi()["components"]["schemas"]
    point = schemas["RunPointRead"]["properties"]
    assert point["dte_peak_to_peak"]["description"].endswith(", m")
    assert "Hz" in point["mesh_frequency_hz"]["description"]
    assert "N·m" in schemas["LtcaLoadCaseSummary"]["properties"]["pinion_torque"]["description"]
    upload = app.openapi()["paths"]["/api/v1/designs/{design_id}/ltca"]["post"]
    assert set(upload["requestBody"]["content"]) == {"text/csv", "application/json",
                                                     "multipart/form-data"}
