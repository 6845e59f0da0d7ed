"""How good is the map: the mapper's grid against the scenario's ground truth, and the forks test.

Arrays in, figures out: the maps and ground truth come from zenav.common.evaluation.series. Ground
truth is zenav.common.scenario.world.ground_truth_grid: a cell is occupied when its centre lies
inside an obstacle that overlaps the height band, the rule the mapper's cells follow.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from zenav.common.grid import OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.world import ground_truth_grid, solids

FORK_NEAR_M = 1.0  # [m] the forks figure: every fork cell occupied before the robot is this close


def gt_window(grid: GridSpec, scenario) -> tuple[slice, slice]:
    """(rows, cols) of `grid` that ground_truth_grid's [0, sx] x [0, sy] cells cover, cell for cell.

    Raises ValueError when the grids do not line up (origin not a whole number of cells away).
    """
    sx, sy = scenario.world.size_m
    r = grid.resolution_m
    w, h = int(math.ceil(sx / r)), int(math.ceil(sy / r))
    c0, r0 = -grid.origin_xy[0] / r, -grid.origin_xy[1] / r
    if abs(c0 - round(c0)) > 1e-6 or abs(r0 - round(r0)) > 1e-6:
        raise ValueError(f"map origin {grid.origin_xy} is not on the ground-truth grid of {r} m cells")
    c0, r0 = int(round(c0)), int(round(r0))
    if c0 < 0 or r0 < 0 or c0 + w > grid.width or r0 + h > grid.height:
        raise ValueError("the map does not cover the ground-truth grid")
    return slice(r0, r0 + h), slice(c0, c0 + w)


def occupancy_figures(occ: np.ndarray, truth: np.ndarray) -> dict:
    """Figures of an int8 map (100 occupied, 0 free, -1 unknown) against a bool truth of one shape.

    Over the cells the LiDAR saw (map not unknown): IoU of occupied cells, false-occupied and missed
    cells. `seen_share`: the share of ground-truth obstacle cells on an obstacle's boundary (a free
    4-neighbour: the only ones a LiDAR can reach) that the map holds as occupied.
    """
    seen = occ != UNKNOWN
    mapped = occ == OCCUPIED
    t = truth & seen
    inter = int((mapped & t).sum())
    union = int((mapped | t).sum())
    pad = np.pad(truth, 1, constant_values=False)
    boundary = truth & ~(pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:])
    nb = int(boundary.sum())
    return {
        "iou_seen": inter / union if union else 1.0,
        "seen_cells": int(seen.sum()),
        "occupied_cells": int(mapped.sum()),
        "truth_cells_seen": int(t.sum()),
        "false_occupied_cells": int((mapped & ~truth).sum()),
        "missed_cells": int((t & ~mapped).sum()),
        "truth_boundary_cells": nb,
        "seen_share": int((boundary & mapped).sum()) / nb if nb else 1.0,
    }


def solid_cells(solids, grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """(cols, rows) of `grid` whose centres lie inside any of `solids` (zenav.common.scenario.world.Solid)."""
    cols, rows = [], []
    for sol in solids:
        reach = math.hypot(sol.half[0], sol.half[1])
        lo = grid.to_cell(np.array([[sol.center[0] - reach, sol.center[1] - reach]]))[0]
        hi = grid.to_cell(np.array([[sol.center[0] + reach, sol.center[1] + reach]]))[0]
        cc, rr = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        xy = grid.cell_center(cc.ravel(), rr.ravel())
        c, s = math.cos(sol.yaw), math.sin(sol.yaw)
        dx, dy = xy[:, 0] - sol.center[0], xy[:, 1] - sol.center[1]
        inside = (np.abs(c * dx + s * dy) <= sol.half[0]) & (np.abs(-s * dx + c * dy) <= sol.half[1])
        inside &= grid.inside(cc.ravel(), rr.ravel())
        cols.append(cc.ravel()[inside])
        rows.append(rr.ravel()[inside])
    if not cols:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    cr = np.unique(np.column_stack((np.concatenate(cols), np.concatenate(rows))), axis=0)
    return cr[:, 0], cr[:, 1]


def forks_figures(map_ticks: np.ndarray, fork_values: np.ndarray, gt_ticks: np.ndarray, gt_xy: np.ndarray,
                  cells_xy: np.ndarray, near_m: float = FORK_NEAR_M) -> dict:
    """Was every fork cell occupied in the map before the robot (ground truth) came within near_m?

    fork_values (T, M): the map's value of each of M fork cells (centres cells_xy (M, 2) [m]) at
    each of T map_ticks; gt_xy (N, 2) [m] at gt_ticks. A cell the robot never came near counts as
    in time if it was marked at all.
    """
    m = len(cells_xy)
    occupied = np.asarray(fork_values).reshape(-1, m) == OCCUPIED
    first_marked = np.where(occupied.any(axis=0), np.asarray(map_ticks)[np.argmax(occupied, axis=0)], -1)
    d = np.linalg.norm(gt_xy[:, None, :] - cells_xy[None, :, :], axis=2) if len(gt_xy) else np.zeros((0, m))
    close = d <= near_m
    first_near = np.where(close.any(axis=0), gt_ticks[np.argmax(close, axis=0)] if len(gt_xy) else -1, -1)
    marked = first_marked >= 0
    in_time = marked & ((first_near < 0) | (first_marked < first_near))
    return {
        "fork_cells": m,
        "fork_cells_marked": int(marked.sum()),
        "fork_cells_marked_before_near": int(in_time.sum()),
        "all_marked_before_near": bool(m > 0 and in_time.all()),
        "near_m": near_m,
        "closest_approach_m": float(d.min()) if d.size else None,
    }


def map_figures(scenario, maps: Iterable[tuple[int, GridSpec, np.ndarray]], gt_ticks: np.ndarray,
                gt_xy: np.ndarray) -> dict:
    """The summary's `map` block: final-map figures against ground truth at the 2D LiDAR height and
    over (0, robot top), and the forks figures when the scenario has forklifts ({} when no map).

    maps: (tick, grid, (H, W) int8 array) of the mapper's maps in the order they were published,
    taken one at a time: only the fork cells' values and the last map are kept (the first map's
    grid places the cells); gt_xy (N, 2) [m] ground truth at gt_ticks (N,).
    """
    grid, ticks, fork_values, last = None, [], [], None
    for tick, map_grid, last in maps:
        if grid is None:
            grid = map_grid
            fc, fr = solid_cells([s for s in solids(scenario) if "_fork_" in s.name], grid)
        ticks.append(tick)
        fork_values.append(last[fr, fc])
    if grid is None:
        return {}
    rows, cols = gt_window(grid, scenario)
    final = last[rows, cols]
    h2d = scenario.sensors.lidar2d.mount_xyz_m[2]
    res = grid.resolution_m
    out = {
        "map_updates": len(ticks),
        "lidar_plane": occupancy_figures(final, ground_truth_grid(scenario, res, (h2d, h2d))),
        "up_to_robot_top": occupancy_figures(final, ground_truth_grid(scenario, res, (0.0, scenario.robot.height_m))),
    }
    if len(fc):
        out["forks"] = forks_figures(np.array(ticks, dtype=np.int64), np.array(fork_values), gt_ticks, gt_xy,
                                     grid.cell_center(fc, fr))
    return out
