"""The axes of a sweep: from flags and from a TOML sweep file, checked, and the random start/goal
pairs of `--pairs N`.

A sweep file holds the same axes as the flags (a flag given on the command line wins):

    scenarios = ["default", "long"]      # names or paths to .toml
    seeds = "1-20"                       # or [1, 2, 5]; a range "A-B" or a list "1,4,7-9"
    modes = ["ekf", "ekf+map"]           # --drive-with modes
    pairs = 10                           # random start/goal pairs per scenario (0: its own)
    pairs_seed = 6
    set = ["time_limit_s=60"]            # --set for every run
    [grid]                               # one axis per key: every combination is a cell
    "planner.planner" = ["rrtconnect", "rrtstar"]
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from zenav.common.errors import ZenavError

FILE_KEYS = ("scenarios", "seeds", "modes", "pairs", "pairs_seed", "margin_m", "set", "grid")
PAIR_MIN_SEPARATION_M = 3.0  # start and goal this far apart at least: a route, not a nudge
_RANGE = re.compile(r"^\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?$")


class SweepError(ZenavError):
    """Bad sweep input (an axis, a range, a file, an executor address): one line, exit 2."""


@dataclass(frozen=True)
class Axes:
    """What to sweep. seeds (None,): each scenario's own seed; pairs 0: each scenario's own route."""
    scenarios: tuple[str, ...] = ("default",)
    seeds: tuple[int | None, ...] = (None,)
    modes: tuple[str, ...] = ("ekf+map",)
    grid: tuple[tuple[str, tuple[str, ...]], ...] = ()
    pairs: int = 0
    pairs_seed: int = 6
    margin_m: float = 0.3  # [m] clearance beyond the circumscribed circle for a drawn pose
    sets: tuple[str, ...] = field(default=())
    # prior maps (zenav run --map): (scenario label, absolute path); label "" for every scenario
    maps: tuple[tuple[str, str], ...] = ()


def parse_range(text: str) -> tuple[int, ...]:
    """'1-20', '3', '1,4,7-9' -> the seeds in order, no repeats; SweepError when malformed."""
    seeds: list[int] = []
    for part in str(text).split(","):
        m = _RANGE.match(part)
        if not m:
            raise SweepError(f"seeds {text!r}: expected a range like 1-20 or a list like 1,4,7-9")
        lo, hi = int(m[1]), int(m[2] if m[2] is not None else m[1])
        if hi < lo:
            raise SweepError(f"seeds {text!r}: range {part.strip()} runs backwards")
        seeds += [s for s in range(lo, hi + 1) if s not in seeds]
    return tuple(seeds)


def parse_maps(items: list[str]) -> tuple[tuple[str, str], ...]:
    """--map [SCENARIO=]MAP.yaml ... -> ((label, absolute path), ...); a bare path is for every
    scenario, SCENARIO= (a scenario's name or file stem) for that one."""
    out: dict[str, str] = {}
    for item in items:
        label, sep, path = item.partition("=")
        if not sep:
            label, path = "", item
        if not path or label in out:
            raise SweepError(f"--map {item!r}: expected [SCENARIO=]MAP.yaml, once per scenario")
        out[label.strip()] = str(Path(path).resolve())
    return tuple(out.items())


def parse_grid(item: str) -> tuple[str, tuple[str, ...]]:
    """--grid KEY=V1,V2 -> (KEY, (V1, V2)); each value is passed to `--set KEY=V` as written."""
    key, sep, values = item.partition("=")
    vals = tuple(v.strip() for v in values.split(",") if v.strip())
    if not sep or not key.strip() or not vals:
        raise SweepError(f"--grid {item!r}: expected KEY=V1,V2,..., e.g. planner.planner=rrtconnect,rrtstar")
    return key.strip(), vals


def read_sweep_file(path: Path) -> dict:
    """A TOML sweep file's axes as flag values (scenarios, seeds, modes, pairs, grid, sets)."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SweepError(f"sweep file {path}: {exc}") from None
    unknown = sorted(set(raw) - set(FILE_KEYS))
    if unknown:
        raise SweepError(f"sweep file {path}: unknown axis {unknown[0]!r}; expected some of {', '.join(FILE_KEYS)}")
    out: dict = {}
    for key in ("scenarios", "modes", "set"):
        if key in raw:
            out[key] = tuple(_strings(raw[key], f"{path}: {key}"))
    if "seeds" in raw:
        seeds = raw["seeds"]
        out["seeds"] = parse_range(",".join(map(str, seeds)) if isinstance(seeds, list) else seeds)
    for key, kind in (("pairs", int), ("pairs_seed", int), ("margin_m", float)):
        if key in raw:
            if not isinstance(raw[key], (int, float)) or isinstance(raw[key], bool):
                raise SweepError(f"sweep file {path}: {key} = {raw[key]!r}: expected a number")
            out[key] = kind(raw[key])
    if "grid" in raw:
        if not isinstance(raw["grid"], dict):
            raise SweepError(f"sweep file {path}: [grid] must be a table of KEY = [values]")
        out["grid"] = tuple((k, tuple(_strings(v, f"{path}: grid.{k}"))) for k, v in raw["grid"].items())
    return out


def _strings(value, where: str) -> list[str]:
    if not isinstance(value, list) or not value:
        raise SweepError(f"sweep file {where}: expected a non-empty list")
    return [v if isinstance(v, str) else _toml_literal(v) for v in value]


def _toml_literal(v) -> str:
    """A value from a TOML file as --set reads it back (true, 0.5, [1, 2])."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_literal(x) for x in v) + "]"
    return repr(v) if isinstance(v, float) else str(v)


def draw_pairs(scenario, n: int, seed: int, margin_m: float) -> list[tuple[tuple, tuple]]:
    """n (start, goal) pairs of (x [m], y [m], yaw [deg]) in the scenario's free space, reproducible
    from seed: x, y uniform on the floor, heading uniform, kept when the circumscribed circle plus
    margin_m is clear of every solid and start and goal are PAIR_MIN_SEPARATION_M apart. Only a
    pose's clearance is checked; whether a route joins the two is for the run to find out."""
    from zenav.common.scenario.world import obstacle_footprints, point_in_obstacles

    rng = np.random.default_rng(seed)
    sx, sy = scenario.world.size_m
    feet = obstacle_footprints(scenario)
    keep = scenario.robot.circumscribed_radius_m + margin_m

    def free_pose():
        while True:
            x, y = rng.uniform(keep, sx - keep), rng.uniform(keep, sy - keep)
            if point_in_obstacles(feet, x, y, keep) is None:
                return round(float(x), 2), round(float(y), 2), round(float(rng.uniform(-180, 180)), 1)

    pairs = []
    while len(pairs) < n:
        a, b = free_pose(), free_pose()
        if math.hypot(a[0] - b[0], a[1] - b[1]) >= PAIR_MIN_SEPARATION_M:
            pairs.append((a, b))
    return pairs
