"""The regression gate: this sweep's cells against a baseline sweep.json.

Per cell present in the baseline: its success rate (higher is better), its collisions (lower) and
the worst value of each GATED figure (aggregate.FIGURES says which way is better). A figure got
worse when it moved the wrong way by more than its tolerance (an absolute amount in the figure's
unit; 0 unless --tolerance FIGURE=X says otherwise). A baseline cell this sweep lacks is a failure;
a figure either side does not have (None) is not compared.
"""

from __future__ import annotations

import json
from pathlib import Path

from zenav.processes.tools.sweep.aggregate import FIGURES, GATED
from zenav.processes.tools.sweep.axes import SweepError

GATE_FIGURES = {"success_rate": "higher", "collisions": "lower",
                **{name: FIGURES[name][1] for name in GATED}}


def parse_tolerances(items: list[str]) -> dict[str, float]:
    """--tolerance FIGURE=X ... -> {FIGURE: X}; SweepError on an unknown figure or a bad number."""
    out = {}
    for item in items or []:
        name, sep, raw = item.partition("=")
        if name not in GATE_FIGURES:
            raise SweepError(f"--tolerance {item!r}: unknown figure; expected one of {', '.join(GATE_FIGURES)}")
        try:
            out[name] = float(raw)
        except ValueError:
            raise SweepError(f"--tolerance {item!r}: expected FIGURE=NUMBER") from None
        if not sep or out[name] < 0:
            raise SweepError(f"--tolerance {item!r}: expected FIGURE=NUMBER >= 0")
    return out


def read_baseline(path: Path) -> dict:
    try:
        cells = json.loads(Path(path).read_text())["cells"]
        for cell in cells.values():
            cell_values(cell)  # a malformed cell is bad input now, not a traceback after the sweep
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise SweepError(f"--baseline {path}: not a sweep.json ({exc!r})") from None
    return cells


def cell_values(cell: dict) -> dict:
    """The gated values of one cell of sweep.json."""
    out = {"success_rate": cell["success_rate"], "collisions": cell["collisions"]}
    for name in GATED:
        out[name] = (cell["figures"].get(name) or {}).get("worst")
    return out


def compare(baseline: dict, current: dict, tolerances: dict[str, float]) -> list[str]:
    """One line per figure that got worse beyond its tolerance (empty: the gate passes)."""
    failures = []
    for name, old_cell in baseline.items():
        if name not in current:
            failures.append(f"{name}: cell missing from this sweep")
            continue
        old, new = cell_values(old_cell), cell_values(current[name])
        for figure, better in GATE_FIGURES.items():
            a, b = old[figure], new[figure]
            if a is None or b is None:
                continue
            worse_by = (b - a) if better == "lower" else (a - b)
            tol = tolerances.get(figure, 0.0)
            if worse_by > tol:
                failures.append(f"{name}: {figure} got worse: {_fmt(a)} -> {_fmt(b)} "
                                f"(tolerance {_fmt(tol)})")
    return failures


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)
