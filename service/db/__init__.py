"""Persistence: ORM models, engine and sessions, array storage, migrations."""
