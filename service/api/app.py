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
from starlette.middleware.gzip import GZipMiddleware

from service.api.authgate import AuthGate
from service.api.deps import SettingsDep
from service.api.docs import install_docs
from service.api.errors import register_error_handlers
from service.api.metrics import install_metrics
from service.api.middleware import BodyLimitMiddleware, DatabaseOutageMiddleware
from service.api.routes import designs, durability, kpis, ltca, results, sensitivity, studies
from service.db.session import engine_for
from service.export import hypodyn_version
from service.schemas.common import Message, ValidationProblem
from service.schemas.health import DatabaseHealth, Health
from service.settings import Settings
from service.web.routes import install_web

log = logging.getLogger(__name__)

API_PREFIX = "/api/v1"
#: Answers from this size on are compressed (for clients sending Accept-Encoding: gzip), at
#: this zlib level: 1 costs about a fifth of the default 9's CPU for a similar size on JSON.
GZIP_MIN_BYTES = 4096
GZIP_LEVEL = 1
DESCRIPTION = """Parameter studies of hypoid-gear dynamics: designs, LTCA datasets, studies
expanded into runs, and their results (summary tables, per-tooth force histories, exports,
plots). Every `/api/v1` endpoint needs `Authorization: Bearer <project token>`, checked before
the body is read (401; a read-only token's POST or DELETE is 403); resources of other projects
answer 404. Every creating POST takes an `Idempotency-Key`: the same request again answers 200
with the first answer, the key with another body or endpoint 409 (docs/security.md). SI units
throughout unless a name says otherwise."""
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
    503: {"model": Message, "description": "database unavailable; retry after the "
                                           "Retry-After header's seconds"},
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
                  openapi_tags=TAGS, generate_unique_id_function=_unique_id,
                  docs_url=None, redoc_url=None)  # served offline by install_docs
    app.state.settings = settings
    # innermost: large JSON answers (a results summary) gzip-compressed for clients that ask
    app.add_middleware(GZipMiddleware, minimum_size=GZIP_MIN_BYTES, compresslevel=GZIP_LEVEL)
    app.add_middleware(BodyLimitMiddleware, limit=settings.max_upload_bytes)
    # outermost: the token is checked before anything reads the body (service.api.authgate)
    app.add_middleware(AuthGate, settings=settings, prefix=API_PREFIX)
    # around everything: a database outage anywhere (the gate included) is a 503 with Retry-After
    app.add_middleware(DatabaseOutageMiddleware)
    register_error_handlers(app)
    api = APIRouter(prefix=API_PREFIX, responses=ERRORS)
    api.include_router(designs.router)
    api.include_router(ltca.router)
    api.include_router(studies.router)
    api.include_router(results.router)
    api.include_router(kpis.router)
    api.include_router(sensitivity.router)
    api.include_router(durability.router)
    app.include_router(api)
    app.include_router(_health_router())
    install_web(app)  # the study browser under /ui/ (service.web)
    install_docs(app)  # /docs and /redoc with packaged assets (service.api.docs)
    install_metrics(app, settings)  # GET /metrics; its timing middleware is the outermost
    return app


def app_from_env() -> FastAPI:
    """Factory for ``uvicorn --factory service.api.app:app_from_env`` (Settings from env)."""
    return create_app(Settings())
