"""Tests import zenav as installed (`pip install -e .`): `zenav.common`, `zenav.processes`, `zenav.models`.

Everything under tests/integration and tests/replay runs real processes over zenoh and is marked
`slow`, so `pytest -m "not slow"` runs the unit and model tests alone.
"""

from pathlib import Path

import pytest

SLOW_DIRS = ("integration", "replay")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if Path(item.fspath).parent.name in SLOW_DIRS:
            item.add_marker(pytest.mark.slow)
