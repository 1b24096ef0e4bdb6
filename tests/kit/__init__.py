"""The test kit: helpers and fixtures shared by the suite areas.

* :mod:`tests.kit.databases`: SQLite and PostgreSQL test databases and their settings,
  emptying tables, row counts, projects with tokens, designs and LTCA datasets;
* :mod:`tests.kit.factories`: request bodies, LTCA files and stored results;
* :mod:`tests.kit.studies`: study specifications;
* :mod:`tests.kit.waits`: bounded waits and the exactly-once check;
* :mod:`tests.kit.api`: the API clients;
* :mod:`tests.kit.servers`: ``hypodyn serve`` in a subprocess on SQLite, restartable on its port;
* :mod:`tests.kit.fixtures`: the fixtures (registered for the whole suite by ``tests/conftest.py``).
"""

from __future__ import annotations

from pathlib import Path

#: The repository root.
ROOT = Path(__file__).resolve().parents[2]
