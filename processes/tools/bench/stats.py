"""The bench's statistics: order statistics of samples, spreads over repeats, CPU-timed calls."""

from __future__ import annotations

import statistics
import time

import numpy as np


def dist(samples) -> dict:
    """{n, min, p50, p99, max, mean} of a sample list (NaN-free); empty -> n=0 and Nones."""
    a = np.asarray(list(samples), dtype=float)
    if a.size == 0:
        return {"n": 0, "min": None, "p50": None, "p99": None, "max": None, "mean": None}
    return {"n": int(a.size), "min": float(a.min()), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max()), "mean": float(a.mean())}


def spread(values) -> dict:
    """min/median/max over repeats of one figure (Nones dropped)."""
    v = [float(x) for x in values if x is not None]
    if not v:
        return {"min": None, "median": None, "max": None, "values": []}
    return {"min": min(v), "median": statistics.median(v), "max": max(v), "values": v}


def repeated(fn, repeats: int) -> dict:
    """Call fn() `repeats` times (each returns a flat {name: number}); spread of each name."""
    runs = [fn() for _ in range(repeats)]
    return {k: spread([r[k] for r in runs]) for k in runs[0]}


# The cores' costs are CPU time of the calling thread, not wall time: on a shared 2-core machine a
# CPU-bound loop is preempted for whole time slices, which wall time would count as its cost.
cpu_clock = time.thread_time


def time_calls(fn, n: int, warmup: int = 3) -> list[float]:
    """CPU seconds (this thread) of each of n calls of fn() (after `warmup` untimed ones)."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(n):
        t0 = cpu_clock()
        fn()
        out.append(cpu_clock() - t0)
    return out


def get(d, *path):
    """d[path[0]][path[1]]..., or None where any step is missing."""
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def safe(fn) -> dict:
    """A measurement whose core API moved on records the error instead of ending the bench."""
    try:
        return fn()
    except Exception as exc:  # any core's failure: the other figures still matter
        return {"error": f"{type(exc).__name__}: {exc}"}
