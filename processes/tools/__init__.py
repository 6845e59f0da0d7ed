"""The tools behind `zenav compare`, `replay`, `diff` and `bench`."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]  # the repository (the install is editable)
