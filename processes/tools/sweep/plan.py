"""The run matrix of a sweep: one Run per scenario x grid combination x mode x pair x seed, its id
(the run folder's name under --out/runs/), its cell (the runs that seeds and pairs repeat), and
the `zenav run` command line that makes it."""

from __future__ import annotations

import itertools
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from zenav.common.errors import ConfigError
from zenav.common.protocol.topics import DRIVE_MODES
from zenav.processes.tools.sweep.axes import Axes, SweepError, draw_pairs

_UNSAFE = re.compile(r"[^A-Za-z0-9._=+,-]")


@dataclass(frozen=True)
class Run:
    index: int
    run_id: str
    cell: str
    scenario: str  # a built-in name or an absolute path to a .toml
    mode: str
    seed: int | None  # None: the scenario's own
    grid: tuple[tuple[str, str], ...]
    pair: int | None = None
    start: tuple | None = None  # (x [m], y [m], yaw [deg]) of a drawn pair
    goal: tuple | None = None
    prior_map: str | None = None  # the map localised against with mapping off (zenav run --map)

    def sets(self, base: tuple[str, ...] = ()) -> list[str]:
        """--set items of this run: the sweep's own, then its grid values, then its pair and map."""
        items = [*base, *(f"{k}={v}" for k, v in self.grid)]
        if self.prior_map is not None:
            items.append(f"mapper.prior_map={json.dumps(self.prior_map)}")
        if self.start is not None:
            items += [f"start=[{self.start[0]}, {self.start[1]}, {self.start[2]}]",
                      f"goals=[{{pose=[{self.goal[0]}, {self.goal[1]}, {self.goal[2]}]}}]"]
        return items

    def namespace(self, sweep_tag: str) -> str:
        """The run's own key prefix, beside its own port: two runs at once never share a key."""
        return f"sweep{sweep_tag}r{self.index}"

    def describe(self) -> dict:
        return {"run_id": self.run_id, "cell": self.cell, "scenario": self.scenario, "mode": self.mode,
                "seed": self.seed, "grid": dict(self.grid), "pair": self.pair, "start": self.start,
                "goal": self.goal, "prior_map": self.prior_map}


def scenario_label(scenario: str) -> str:
    return Path(scenario).stem


def cell_name(scenario: str, mode: str, grid: tuple[tuple[str, str], ...]) -> str:
    """'default | ekf+map' or 'default | ekf+map | planner.planner=rrtstar'."""
    return " | ".join([scenario_label(scenario), mode, *(f"{k}={v}" for k, v in grid)])


def build(axes: Axes) -> list[Run]:
    """Every run of the sweep, checked: unknown modes, scenarios and grid keys raise SweepError."""
    from zenav.common.runtime.flags import parse_set
    from zenav.common.scenario.load import load

    bad = [m for m in axes.modes if m not in DRIVE_MODES]
    if bad:
        raise SweepError(f"mode {bad[0]!r}: expected some of {', '.join(DRIVE_MODES)}")
    combos = list(itertools.product(*[[(k, v) for v in vals] for k, vals in axes.grid]))
    maps = dict(axes.maps)
    unknown = sorted(set(maps) - {""} - {scenario_label(s) for s in axes.scenarios})
    if unknown:
        raise SweepError(f"--map {unknown[0]}=...: not a scenario of the sweep")
    runs: list[Run] = []
    for scenario in axes.scenarios:
        prior = maps.get(scenario_label(scenario), maps.get(""))
        for grid in combos:
            try:
                sc = load(scenario, parse_set([*axes.sets, *(f"{k}={v}" for k, v in grid)]))
                if prior is not None:
                    check_map(prior, sc)
            except (ConfigError, SweepError) as exc:
                raise SweepError(f"{scenario_label(scenario)}: {exc}") from None
            pairs = draw_pairs(sc, axes.pairs, axes.pairs_seed, axes.margin_m) if axes.pairs else [(None, None)]
            for mode, (p, (start, goal)), seed in itertools.product(axes.modes, enumerate(pairs), axes.seeds):
                pair = p if start is not None else None
                runs.append(Run(len(runs), run_id(scenario, mode, grid, pair, seed if seed is not None else sc.seed),
                                cell_name(scenario, mode, grid), scenario, mode, seed, tuple(grid), pair,
                                start, goal, prior))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        raise SweepError("two runs of the sweep have the same id: an axis repeats a value")
    return runs


def check_map(path: str, scenario) -> None:
    """ConfigError when the map at `path` is missing, malformed or holds nothing of the scenario's
    grid (what `zenav run --map` would refuse, found before any run)."""
    from zenav.common.grid import GridSpec
    from zenav.common.mapfile import load_map, resample

    resample(load_map(Path(path)), GridSpec.covering(scenario.world.size_m, scenario.mapper.resolution_m))


def run_id(scenario: str, mode: str, grid, pair: int | None, seed: int) -> str:
    """default.ekf+map.planner.planner=rrtstar.p03.s7: readable, one folder name."""
    parts = [scenario_label(scenario), mode, *(f"{k}={v}" for k, v in grid)]
    if pair is not None:
        parts.append(f"p{pair:02d}")
    parts.append(f"s{seed}")
    return _UNSAFE.sub("_", ".".join(parts))


def command(run: Run, run_dir: Path, sets: tuple[str, ...], namespace: str) -> list[str]:
    """The ordinary `zenav run` of one run, on this interpreter."""
    cmd = [sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", run.scenario,
           "--drive-with", run.mode, "--out", str(run_dir), "--namespace", namespace, "--quiet"]
    if run.seed is not None:
        cmd += ["--seed", str(run.seed)]
    for item in run.sets(sets):
        cmd += ["--set", item]
    return cmd


def read_complete(run_dir: Path) -> dict | None:
    """The run's summary when the run ended (not running, not interrupted, not crashed), else None."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if summary.get("outcome") in (None, "running") or summary.get("interrupted", True):
        return None
    return summary
