"""Settings: the database URL is checked where it is read, naming the field and the reason."""

from __future__ import annotations

import importlib.util
from importlib.machinery import ModuleSpec

import pytest
from pydantic import ValidationError

from service.settings import Settings

pytestmark = pytest.mark.unit


def test_postgresql_urls_get_the_psycopg_driver() -> None:
    settings = Settings(database_url="postgresql://postgres@127.0.0.1:5432/hypodyn")
    assert settings.database == "postgresql+psycopg://postgres@127.0.0.1:5432/hypodyn"


def test_an_unknown_database_is_refused_by_name() -> None:
    with pytest.raises(ValidationError) as err:
        Settings(database_url="mysql://root@localhost/hypodyn")
    (problem,) = err.value.errors()
    assert problem["loc"] == ("database_url",)
    assert problem["msg"] == "Value error, database_url must be sqlite:///… or postgresql://…"


def test_postgresql_without_its_driver_says_which_extra_to_install(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """An installation without the postgresql extra (simulated: psycopg is installed here)."""
    real = importlib.util.find_spec

    def find_spec(name: str, package: str | None = None) -> ModuleSpec | None:
        return None if name == "psycopg" else real(name, package)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    with pytest.raises(ValidationError) as err:
        Settings(database_url="postgresql://postgres@127.0.0.1:5432/hypodyn")
    (problem,) = err.value.errors()
    assert problem["loc"] == ("database_url",)
    assert problem["msg"] == ("Value error, a PostgreSQL database needs its driver, psycopg: "
                              "python -m pip install 'hypodyn[postgresql]'")
    assert Settings(database_url="sqlite:///hypodyn.db").database == "sqlite:///hypodyn.db"
