"""`zenav sweep`: many ordinary `zenav run` runs over axes (scenarios, seeds, drive modes, parameter
grids, random start/goal pairs), run here or on a Ray cluster, aggregated per cell of the grid into
sweep.json, report.md and report.html, and optionally gated against an earlier sweep.json.

axes.py (the axes from flags and a TOML file), plan.py (the run matrix, run ids, one run's command),
local.py and ray_exec.py (executors), aggregate.py (figures and cells), report.py, gate.py, cli.py.
"""
