"""The HTTP API (FastAPI): ``create_app(settings)`` in :mod:`service.api.app`."""
