"""The application factory: ``create_app(settings)`` builds the API for one Settings.

Nothing is built at import time, so tests and ``hypodyn serve`` each inject their own Settings.
The database schema is not created here: ``hypodyn serve``, the workers and the tests call
:func:`service.db.migrations.upgrade_database` first.
"""

from __future__ import annotations

import logging

from fastapi import APIRouter, FastAPI, Response, status
from fastapi.routing import APIRoute
from sqlalchemy import text

from service.api.deps import SettingsDep
from service.api.errors import register_error_handlers
from service.api.middleware import BodyLimitMiddleware
from service.api.routes import designs, durability, ltca, results, studies
from service.db.session import engine_for
from service.export import hypodyn_version
from service.schemas.common import Message, ValidationProblem
from service.schemas.health import DatabaseHealth, Health
from service.settings import Settings

log = logging.getLogger(__name__)

API_PREFIX = "/api/v1"
DESCRIPTION = """Parameter studies of hypoid-gear dynamics: designs, LTCA datasets, studies
expanded into runs, and their results (summary tables, per-tooth force histories, exports,
plots). Every `/api/v1` endpoint needs `Authorization: Bearer <project token>`; resources of
other projects answer 404. SI units throughout unless a name says otherwise."""
TAGS = [
    {"name": "designs", "description": "validated gear-pair designs, deduplicated by content"},
    {"name": "ltca", "description": "LTCA uploads (neutral format) and their mesh parameters"},
    {"name": "studies", "description": "parameter studies and their runs"},
    {"name": "results", "description": "summary tables, tooth histories, exports and plots"},
    {"name": "durability", "description": "fatigue damage, life, safety factors and K_v from "
                                          "stored per-tooth force histories, computed by workers"},
    {"name": "health", "description": "liveness, mode and database reachability (open)"},
]
#: Error responses every authenticated endpoint can give (documented once, on the router).
ERRORS: dict[int | str, dict[str, object]] = {
    401: {"model": Message, "description": "missing or invalid bearer token"},
    404: {"model": Message, "description": "unknown id, or another project's resource"},
    422: {"model": ValidationProblem, "description": "invalid input; every problem located"},
}


def _unique_id(route: APIRoute) -> str:
    """``<tag>-<function name>``: clean method names for generated clients."""
    return f"{route.tags[0]}-{route.name}" if route.tags else route.name


def _health_router() -> APIRouter:
    router = APIRouter(tags=["health"])

    @router.get("/health", summary="Liveness, mode and database reachability",
                responses={503: {"model": Health, "description": "database unreachable"}})
    def health(settings: SettingsDep, response: Response) -> Health:
        engine = engine_for(settings)
        try:
            with engine.connect() as conn:
                conn.execute(text("SELECT 1"))
            db = DatabaseHealth(reachable=True, dialect=engine.dialect.name)
        except Exception as exc:  # any failure means "not reachable"; report it, don't raise
            log.warning("health: database unreachable: %s", exc)
            db = DatabaseHealth(reachable=False, dialect=engine.dialect.name,
                                error=type(exc).__name__)
            response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
        return Health(status="ok" if db.reachable else "degraded", version=hypodyn_version(),
                      mode=settings.mode, database=db)

    return router


def create_app(settings: Settings | None = None) -> FastAPI:
    """The hypodyn API for ``settings`` (default: from the environment, ``HYPODYN_*``)."""
    settings = settings if settings is not None else Settings()
    app = FastAPI(title="hypodyn", version=hypodyn_version(), description=DESCRIPTION,
                  openapi_tags=TAGS, generate_unique_id_function=_unique_id)
    app.state.settings = settings
    app.add_middleware(BodyLimitMiddleware, limit=settings.max_upload_bytes)
    register_error_handlers(app)
    api = APIRouter(prefix=API_PREFIX, responses=ERRORS)
    api.include_router(designs.router)
    api.include_router(ltca.router)
    api.include_router(studies.router)
    api.include_router(results.router)
    api.include_router(durability.router)
    app.include_router(api)
    app.include_router(_health_router())
    return app


def app_from_env() -> FastAPI:
    """Factory for ``uvicorn --factory service.api.app:app_from_env`` (Settings from env)."""
    return create_app(Settings())
