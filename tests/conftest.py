"""Tests import zenav as installed (`pip install -e .`): `zenav.common`, `zenav.processes`, `zenav.models`."""
