"""The tools behind `zenav compare`, `replay`, `diff` and `bench`."""
