"""The root of the suite: the fixture kit for every folder, and the tier guard.

Every test has exactly one tier marker (``unit``, ``physics``, ``integration``, ``e2e``;
declared in pyproject.toml), set per module with ``pytestmark = pytest.mark.<tier>``; doctests
(``--doctest-modules`` on ``solver/`` and ``service/``) are ``unit``. A test with no tier or
with several fails the collection, naming the test.
"""

from __future__ import annotations

import pytest
from _pytest.doctest import DoctestItem  # exported as pytest.DoctestItem only by newer pytest

pytest_plugins = ("tests.kit.fixtures",)

#: The test tiers, as registered in pyproject.toml ([tool.pytest.ini_options] markers).
TIERS = ("unit", "physics", "integration", "e2e")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark doctests ``unit``; refuse any test without exactly one tier (before ``-m``
    deselects anything, so the guard covers the whole collection)."""
    wrong: list[str] = []
    for item in items:
        if isinstance(item, DoctestItem):
            item.add_marker(pytest.mark.unit)
        tiers = sorted({m.name for m in item.iter_markers() if m.name in TIERS})
        if len(tiers) != 1:
            wrong.append(f"  {item.nodeid}: {', '.join(tiers) if tiers else 'no tier'}")
    if wrong:
        raise pytest.UsageError(
            f"{len(wrong)} test(s) without exactly one tier marker of {', '.join(TIERS)} "
            "(set pytestmark = pytest.mark.<tier> in the module):\n" + "\n".join(wrong))
