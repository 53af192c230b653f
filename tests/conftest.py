"""Test-suite order: the tests marked ``slow`` first.

On two workers (``make unit``) the long tests then run while the short ones fill the other
worker, instead of one long test running alone at the end.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Move the ``slow`` tests to the front, keeping the order within each part."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
