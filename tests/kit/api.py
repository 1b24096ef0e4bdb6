"""The clients of the API tests: one in-process app, authenticated as projects A and B."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from service.settings import Settings
from tests.kit.databases import Tenant

if TYPE_CHECKING:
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
